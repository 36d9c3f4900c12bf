"""Errors raised by the audit engine."""
from __future__ import annotations

__all__ = ["CoreError", "CorpusError", "ConfigError"]


class CoreError(ValueError):
    """Base class of every error the engine raises for bad input."""


class CorpusError(CoreError):
    """The corpus cannot be audited as given (empty, too short, NaN, inconsistent shapes)."""


class ConfigError(CoreError):
    """A parameter or configuration value is out of range or unknown."""
