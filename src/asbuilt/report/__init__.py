"""Reports: HTML pages (jinja2 templates shipped in the package) and the figures they show."""

from asbuilt.report.html import render_page

__all__ = ["render_page"]
