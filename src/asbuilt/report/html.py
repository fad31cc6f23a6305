"""HTML pages from the jinja2 templates in ``report/templates`` (autoescaped, no network at view time)."""

from __future__ import annotations

from functools import cache
from typing import Any

__all__ = ["render_page"]


@cache
def _environment() -> Any:
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.PackageLoader("asbuilt.report", "templates"),
        autoescape=jinja2.select_autoescape(["html"]),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters["mm"] = lambda v, digits=3: "–" if v is None else f"{v:.{digits}f}"
    env.filters["num"] = lambda v, digits=4: "–" if v is None else f"{v:.{digits}g}"
    return env


def render_page(template: str, **context: Any) -> str:
    """Render ``templates/TEMPLATE`` with ``context`` and return the HTML text."""
    return str(_environment().get_template(template).render(**context))
