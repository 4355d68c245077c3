"""Exceptions of the geometry pipeline.

Every error carries a stable, machine-readable ``code`` (snake_case) and a
human sentence. The service maps ``InvalidInput`` to HTTP 4xx / CLI exit 2 and
every other ``PipelineError`` to a failed job / CLI exit 1.
"""

from __future__ import annotations


class PipelineError(Exception):
    """Base class of all pipeline failures."""

    default_code = "pipeline_error"

    def __init__(self, message: str, *, code: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.code = code or self.default_code

    def __str__(self) -> str:
        return self.message


class InvalidInput(PipelineError):
    """The user's input cannot be processed (bad bytes, bad geometry, bad parameters)."""

    default_code = "invalid_input"


class ReconstructionFailed(PipelineError):
    """No strategy produced a solid that passes the quality gates."""

    default_code = "reconstruction_failed"


class ExportFailed(PipelineError):
    """Writing or re-reading an output format failed."""

    default_code = "export_failed"
