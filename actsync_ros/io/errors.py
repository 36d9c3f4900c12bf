"""Errors of the readers and writers."""
from __future__ import annotations

from ..core.errors import CoreError

__all__ = ["ReaderError", "WriterError"]


class ReaderError(CoreError):
    """An input cannot be read: missing, wrong format, or missing required content."""


class WriterError(CoreError):
    """An output cannot be written (refused or failed); nothing was left half-written."""
