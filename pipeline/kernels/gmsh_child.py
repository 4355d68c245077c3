"""gmsh in a child process under a wall-clock limit.

gmsh's mesher is C++ that does not return to Python while it works: a 3D
Delaunay that never finishes (seen on a corpus STEP) would hold the job past
every cancellation and the soft time limit, which both arrive as Python
exceptions. :func:`run_in_child` therefore runs one gmsh function in a fresh
interpreter (``sys.executable -m pipeline.kernels.gmsh_child DIR PARENT_PID``) and
waits for it in Python, calling the progress callback meanwhile; on timeout, or
when the callback or a signal handler raises in the parent, the child's process
group is killed. Not ``multiprocessing`` fork: the worker process already runs
GNU OpenMP (numba), and a forked copy of it aborts.

Inputs and outputs travel as pickles through a private (0700) temporary
directory that only this process and its child write; nothing from outside is
ever unpickled. Files in DIR: ``call.pkl`` ``{"target": "module:function",
"kwargs": {...}}``; ``steps.jsonl`` one ``[step, fraction]`` line per step
(appended by the child); ``result.pkl`` ``{"value": ...}`` or ``{"error": message}``;
``stderr.txt``.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import os
import pickle
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from typing import Any

from pipeline.errors import ExportFailed
from pipeline.tolerances import GMSH_CHILD_POLL_S, GMSH_CHILD_PROGRESS_S

__all__ = ["ChildCall", "run_in_child", "start_in_child"]

_CALL, _PROGRESS, _RESULT, _STDERR = "call.pkl", "steps.jsonl", "result.pkl", "stderr.txt"
#: The directory holding the ``pipeline`` package: the child's working directory,
#: so that ``-m pipeline.kernels.gmsh_child`` imports this very copy of the package.
_PACKAGE_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
_PR_SET_PDEATHSIG = 1


def run_in_child(target: str, kwargs: dict[str, Any], *, timeout_s: float, label: str,
                 on_step: Callable[[str, float], None] | None = None,
                 on_start: Callable[[int], None] | None = None) -> Any:
    """Return ``target(**kwargs, on_step=...)`` computed in a child process.

    Parameters
    ----------
    target : ``"pipeline.module:function"``, a public function (``*_in_process``)
        that takes the keyword ``on_step`` (a ``(step, fraction)`` callback) besides
        ``kwargs``.
    kwargs : picklable keyword arguments.
    timeout_s : wall-clock limit (s) for the whole child, start-up included.
    label : what the child makes, for the timeout message ("3D mesh").
    on_step : called with every step of the child, in order, and with its latest
        step again every ``GMSH_CHILD_PROGRESS_S`` while waiting; whatever it
        raises kills the child and propagates unchanged.
    on_start : called with the child's pid once it runs (tests).

    Raises
    ------
    ExportFailed
        Timeout, an error raised in the child (its message), or a child that
        died without a result (exit status or signal).
    """
    with start_in_child(target, kwargs, timeout_s=timeout_s, label=label) as call:
        if on_start is not None:
            on_start(call.pid)
        return call.result(on_step)


class ChildCall:
    """A :func:`run_in_child` call started and not waited for yet: the caller does other
    work meanwhile (the child runs on the other core) and then asks for :meth:`result`.
    Used as a context manager, leaving the ``with`` block kills a child whose result was
    not taken (an exception in between, a cancelled job)."""

    def __init__(self, target: str, kwargs: dict[str, Any], *, timeout_s: float,
                 label: str) -> None:
        self.label, self.timeout_s = label, timeout_s
        self.started = time.monotonic()
        self._dir = tempfile.TemporaryDirectory(prefix="to2cad_gmsh_")
        self._tmp = self._dir.name
        try:
            with open(os.path.join(self._tmp, _CALL), "wb") as fh:
                pickle.dump({"target": target, "kwargs": kwargs}, fh,
                            protocol=pickle.HIGHEST_PROTOCOL)
            with open(os.path.join(self._tmp, _STDERR), "wb") as err:
                self._proc = subprocess.Popen(
                    [sys.executable, "-m", "pipeline.kernels.gmsh_child", self._tmp,
                     str(os.getpid())],
                    cwd=_PACKAGE_ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                    stderr=err, start_new_session=True, close_fds=True)
        except BaseException:
            self._dir.cleanup()
            raise
        self._closed = False

    @property
    def pid(self) -> int:
        return self._proc.pid

    def result(self, on_step: Callable[[str, float], None] | None = None) -> Any:
        """Wait for the child (until ``timeout_s`` after its start) and return its value;
        raises as :func:`run_in_child` does. The child's steps made before this call are
        passed to ``on_step`` first."""
        if self._closed:
            raise RuntimeError(f"the {self.label} child's result was taken already")
        try:
            remaining = self.timeout_s - (time.monotonic() - self.started)
            _wait(self._proc, self._tmp, remaining, self.label, on_step,
                  limit_s=self.timeout_s)
            return _result(self._proc, self._tmp)
        except BaseException:
            _kill(self._proc)
            raise
        finally:
            self.close()

    def close(self) -> None:
        """Kill the child if it still runs, and remove its directory."""
        if self._closed:
            return
        self._closed = True
        if self._proc.poll() is None:
            _kill(self._proc)
        self._dir.cleanup()

    def __enter__(self) -> ChildCall:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def start_in_child(target: str, kwargs: dict[str, Any], *, timeout_s: float,
                   label: str) -> ChildCall:
    """Start ``target(**kwargs, on_step=...)`` in a child process and return at once
    (see :func:`run_in_child` for the arguments; :meth:`ChildCall.result` waits)."""
    return ChildCall(target, kwargs, timeout_s=timeout_s, label=label)


def _wait(proc: subprocess.Popen[bytes], tmp: str, timeout_s: float, label: str,
          on_step: Callable[[str, float], None] | None, *,
          limit_s: float | None = None) -> None:
    """Poll the child; forward each of its steps in order (stage timing, callbacks
    waiting for a step) and repeat the latest every ``GMSH_CHILD_PROGRESS_S``
    (cancellation checks). Kills it ``timeout_s`` from now (``limit_s``: the limit the
    message names, when part of it was spent before the wait)."""
    start = last_report = time.monotonic()
    log = _StepLog(os.path.join(tmp, _PROGRESS))
    while True:
        try:
            proc.wait(timeout=GMSH_CHILD_POLL_S)
            done = True
        except subprocess.TimeoutExpired:
            done = False
        now = time.monotonic()
        if on_step is not None:
            new = log.read_new()
            if not new and log.last is not None and now - last_report >= GMSH_CHILD_PROGRESS_S:
                new = [log.last]
            for step in new:
                last_report = now
                on_step(*step)
        if done:
            return
        if now - start > timeout_s:
            log.read_new()
            where = f" (it was at '{log.last[0]}')" if log.last else ""
            _kill(proc)
            limit = timeout_s if limit_s is None else limit_s
            raise ExportFailed(f"gmsh did not finish the {label} within {limit:g} s{where}.")


class _StepLog:
    """Reader of the child's step log: one JSON ``[step, fraction]`` per line."""

    def __init__(self, path: str) -> None:
        self.path, self.offset = path, 0
        self.last: tuple[str, float] | None = None

    def read_new(self) -> list[tuple[str, float]]:
        try:
            with open(self.path, "rb") as fh:
                fh.seek(self.offset)
                data = fh.read()
        except OSError:  # not written yet
            return []
        complete = data[:data.rfind(b"\n") + 1]
        self.offset += len(complete)
        steps = []
        for line in complete.splitlines():
            step, fraction = json.loads(line)
            steps.append((str(step), float(fraction)))
        if steps:
            self.last = steps[-1]
        return steps


def _kill(proc: subprocess.Popen[bytes]) -> None:
    """SIGKILL the child's whole process group (its own session) and reap it."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)
    with contextlib.suppress(ProcessLookupError):
        proc.kill()
    proc.wait()


def _result(proc: subprocess.Popen[bytes], tmp: str) -> Any:
    try:
        with open(os.path.join(tmp, _RESULT), "rb") as fh:
            result = pickle.load(fh)
    except (OSError, EOFError, pickle.UnpicklingError):
        result = None
    if isinstance(result, dict) and "value" in result:
        return result["value"]
    if isinstance(result, dict) and "error" in result:
        raise ExportFailed(str(result["error"]))
    code = proc.returncode
    if code is not None and code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        hint = " (out of memory?)" if -code == signal.SIGKILL else ""
        raise ExportFailed(f"the gmsh child process was killed by {name}{hint} before "
                           "it finished.")
    with open(os.path.join(tmp, _STDERR), "rb") as fh:
        tail = fh.read()[-400:].decode("utf-8", "replace").strip()
    raise ExportFailed(f"the gmsh child process exited with status {code} without a "
                       f"result{': ' + tail if tail else ''}.")


# --- the child -------------------------------------------------------------------


def _die_with_parent(parent_pid: int) -> None:
    """Ask Linux to SIGKILL this process when its parent dies (a hard time limit
    SIGKILLs the worker process, which cannot kill its child then)."""
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL))
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)


def _child_main(tmp: str, parent_pid: int) -> int:
    _die_with_parent(parent_pid)

    def on_step(step: str, fraction: float) -> None:
        with open(os.path.join(tmp, _PROGRESS), "a") as fh:
            fh.write(json.dumps([step, fraction]) + "\n")

    try:
        with open(os.path.join(tmp, _CALL), "rb") as fh:
            call = pickle.load(fh)
        module, name = call["target"].split(":")
        function = getattr(importlib.import_module(module), name)
        result: dict[str, Any] = {"value": function(**call["kwargs"], on_step=on_step)}
    except ExportFailed as exc:
        result = {"error": exc.message}
    except BaseException as exc:  # noqa: BLE001 - everything goes back to the parent
        result = {"error": f"gmsh failed: {type(exc).__name__}: {str(exc).strip()}"}
    partial = os.path.join(tmp, _RESULT + ".part")
    with open(partial, "wb") as out:
        pickle.dump(result, out, protocol=pickle.HIGHEST_PROTOCOL)
    os.replace(partial, os.path.join(tmp, _RESULT))
    return 0


if __name__ == "__main__":
    status = _child_main(sys.argv[1], int(sys.argv[2]))
    sys.stderr.flush()
    os._exit(status)  # the result is written: skip tearing down gmsh's/OCP's globals
