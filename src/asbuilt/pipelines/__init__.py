"""Pipelines chain stages for one job; the CLI commands are thin shells over them."""
