"""actsync_ros: audit and repair temporal action-label misalignment in robot demonstrations."""
from __future__ import annotations

from typing import Any

__version__ = "0.1.0"
__all__ = ["load", "audit", "__version__"]


def load(*inputs: Any, **options: Any) -> Any:
    """Read one or more inputs (any supported format) into a ``Corpus``. No auditing."""
    from .io import load as _load

    return _load(*inputs, **options)


def audit(corpus: Any, **options: Any) -> Any:
    """Audit a corpus; returns an ``AuditReport`` (``report.to_dict()`` is the JSON report)."""
    from .core import audit as _audit

    return _audit(corpus, **options)
