"""Scanning stages: structured light (``asbuilt.scan.structured_light``)."""
