"""One function call run in a second Python process, so that a pipeline uses both cores.

What it is for: OCCT's calls (STEP reading, tessellation) hold the GIL, so a thread cannot run numpy
work beside them, and an inspection's alignment and its full clean-up are both mostly Python-driven
numpy work that would take turns on the GIL; a second process runs one beside the other. The call's
arguments and result travel pickled through pipes (~50 ms for a million points).

Why not :mod:`multiprocessing`: its ``spawn`` start imports the caller's ``__main__`` again in the
child, so a user's script without an ``if __name__ == "__main__"`` guard would run a second time; the
child here is ``python -m asbuilt.pipelines._worker`` and imports only what the call needs.

Protocol: the parent writes ``pickle((module, qualname, args, kwargs))`` to the child's stdin (from a
thread, so that the parent goes on while the child starts); the child answers ``pickle(("ok", value))``
or ``pickle(("error", exception))`` on its original stdout, with fd 1 pointed at stderr meanwhile so that
engines printing to stdout cannot corrupt the answer.

The child's BLAS (numpy's OpenBLAS) runs on one thread: the child runs beside its parent, and on a
machine with as many busy threads as cores a two-thread OpenBLAS waits for its descheduled thread
in every call (an (N, 3) x (3, 3) product at 1M points: 0.036 s on one thread, 0.67 s on two).
"""

from __future__ import annotations

import logging
import os
import pickle
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

__all__ = ["BackgroundCall"]


class BackgroundCall:
    """``function(*args, **kwargs)`` started in a second process; :meth:`result` waits for it.

    ``function`` must be a module-level function (it is named, not pickled), its arguments and result
    picklable. If the second process cannot start or dies without answering, :meth:`result` logs a
    warning and makes the call in this process; an exception the call raised is raised again here.
    """

    def __init__(self, function: Callable[..., Any], *args: Any, **kwargs: Any) -> None:
        self._call = (function, args, kwargs)
        payload = pickle.dumps((function.__module__, function.__qualname__, args, kwargs),
                               protocol=pickle.HIGHEST_PROTOCOL)
        package_root = str(Path(__file__).resolve().parents[2])  # the folder holding asbuilt/
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [package_root,
                                                                           os.environ.get("PYTHONPATH")])),
               "OPENBLAS_NUM_THREADS": "1"}
        self._process: subprocess.Popen[bytes] | None = None
        try:
            self._process = subprocess.Popen([sys.executable, "-m", "asbuilt.pipelines._worker"],
                                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env)
        except OSError as exc:
            log.warning("cannot start a second process (%s); the call runs in this one", exc)
            return
        self._sender = threading.Thread(target=self._send, args=(payload,), daemon=True)
        self._sender.start()

    def _send(self, payload: bytes) -> None:
        assert self._process is not None and self._process.stdin is not None
        try:
            self._process.stdin.write(payload)
            self._process.stdin.close()
        except OSError:  # the child died; result() notices
            pass

    def result(self) -> Any:
        """The call's return value (waits for the second process)."""
        function, args, kwargs = self._call
        if self._process is None:
            return function(*args, **kwargs)
        assert self._process.stdout is not None
        with self._process.stdout:
            answer = self._process.stdout.read()
        self._sender.join()
        code = self._process.wait()
        try:
            status, value = pickle.loads(answer)
        except Exception:
            log.warning("the second process stopped (exit code %s) without an answer; the call runs in this one",
                        code)
            return function(*args, **kwargs)
        if status == "error":
            raise value
        return value

    def close(self) -> None:
        """Stop the second process if it still runs (the result is not wanted any more)."""
        if self._process is None:
            return
        if self._process.poll() is None:
            self._process.kill()
            self._process.wait()
        self._sender.join()
        for pipe in (self._process.stdin, self._process.stdout):
            if pipe is not None:
                pipe.close()


def _serve() -> None:
    """The child's side: read one call from stdin, answer on the original stdout."""
    from asbuilt import _open3d_import

    _open3d_import.install()
    answer = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # anything printed from now on goes to stderr
    module, qualname, args, kwargs = pickle.loads(sys.stdin.buffer.read())
    import importlib

    function: Any = importlib.import_module(module)
    for name in qualname.split("."):
        function = getattr(function, name)
    try:
        reply: tuple[str, Any] = ("ok", function(*args, **kwargs))
    except Exception as exc:
        reply = ("error", exc)
    pickle.dump(reply, answer, protocol=pickle.HIGHEST_PROTOCOL)
    answer.close()


if __name__ == "__main__":
    _serve()
