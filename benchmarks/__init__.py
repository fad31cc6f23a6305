"""Accuracy and speed benchmarks. ``make bench`` runs them all; each writes JSON to ``benchmarks/results/``."""
