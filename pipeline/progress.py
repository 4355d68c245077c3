"""Progress callbacks whose exceptions cross every ``except Exception`` unchanged.

The worker cancels a job by raising (e.g. ``JobCancelled``) from the progress
callback. Stages convert unexpected OCC/gmsh errors into pipeline errors with
``except Exception``; a callback exception must not be converted. :func:`guard`
wraps the callback so that whatever it raises travels as :class:`ProgressAbort`
(a ``BaseException``), and :func:`run_pipeline` re-raises the original object.
"""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["ProgressAbort", "ProgressFn", "guard"]

ProgressFn = Callable[[str, float], None]


class ProgressAbort(BaseException):  # noqa: N818 - it carries, it is not an error
    """Carrier of the exception raised by a progress callback."""

    def __init__(self, original: BaseException) -> None:
        super().__init__(original)
        self.original = original


def guard(callback: ProgressFn | None) -> ProgressFn:
    """A callable that forwards to ``callback`` (or does nothing) and wraps its errors."""

    def call(stage: str, fraction: float) -> None:
        if callback is None:
            return
        try:
            callback(stage, fraction)
        except ProgressAbort:
            raise
        except BaseException as exc:  # noqa: BLE001 - must carry everything, even SystemExit
            raise ProgressAbort(exc) from None

    return call


#: Top-level packages whose exceptions are the host's control flow, never geometry
#: failures (Celery's SoftTimeLimitExceeded comes from billiard, raised asynchronously).
_HOST_PACKAGES = frozenset({"billiard", "celery", "kombu"})


def reraise_if_host(exc: BaseException) -> None:
    """Re-raise ``exc`` unchanged if it is not a geometry failure to be converted.

    Called first in every broad ``except Exception`` of the pipeline, so that a
    time limit from the worker host or a MemoryError is never reported as
    ``reconstruction_failed`` / ``export_failed``.
    """
    if isinstance(exc, MemoryError) or type(exc).__module__.split(".")[0] in _HOST_PACKAGES:
        raise exc
