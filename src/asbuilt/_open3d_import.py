"""Open3D without its plotly/dash viewer until that viewer is used.

``import open3d`` imports ``open3d.visualization.draw_plotly`` and with it dash, plotly, flask and
werkzeug: ~0.2 s on an idle core, ~0.6 s on a busy one, in every process that uses Open3D (an
inspection has two: the command's and the clean-up's). asbuilt never draws with plotly.
:func:`install` puts a stand-in for that one module on the import path: the names it exports
(``get_plotly_fig``, ``draw_plotly``, ``draw_plotly_server``) and any other attribute import the real
module at their first use and forward to it, so a user's plotly drawing still works.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import sys
from collections.abc import Callable, Sequence
from types import ModuleType
from typing import Any

__all__ = ["install"]

_MODULE = "open3d.visualization.draw_plotly"
_EXPORTED = ("get_plotly_fig", "draw_plotly", "draw_plotly_server")  # what open3d.visualization imports
_real: list[ModuleType] = []


def _real_module() -> ModuleType:
    """The real ``draw_plotly`` module, imported at the first call (plotly and dash with it)."""
    if not _real:
        import open3d.visualization

        spec = importlib.machinery.PathFinder.find_spec(_MODULE, list(open3d.visualization.__path__))
        if spec is None or spec.loader is None:
            raise ImportError(f"cannot find {_MODULE}")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        _real.append(module)
    return _real[0]


def _forward(name: str) -> Callable[..., Any]:
    def call(*args: Any, **kwargs: Any) -> Any:
        return getattr(_real_module(), name)(*args, **kwargs)

    call.__name__ = call.__qualname__ = name
    return call


class _StandIn(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds and fills the stand-in module for ``open3d.visualization.draw_plotly`` only."""

    def find_spec(self, fullname: str, path: Sequence[str] | None,
                  target: ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        return importlib.util.spec_from_loader(fullname, self) if fullname == _MODULE else None

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType | None:
        return None  # the default module object

    def exec_module(self, module: ModuleType) -> None:
        for name in _EXPORTED:
            setattr(module, name, _forward(name))
        setattr(module, "__getattr__", lambda name: getattr(_real_module(), name))  # noqa: B010 (PEP 562)


def install() -> None:
    """Let the next ``import open3d`` skip the plotly viewer (no effect once Open3D is imported)."""
    if "open3d" not in sys.modules and not any(isinstance(f, _StandIn) for f in sys.meta_path):
        sys.meta_path.insert(0, _StandIn())
