"""actsync_ros: audit and repair temporal action-label misalignment in robot demonstrations.

``load(*inputs, state_keys=None, state_topic=None, action_topic=None, sessions=None,
bag_config=None)`` reads any supported input into a ``Corpus``;
``audit(corpus, config=None, **settings)`` returns an ``AuditReport`` (``settings``: any
``AuditConfig`` field by name, e.g. ``max_shift=10``). ``help(actsync_ros.load)`` and
``help(actsync_ros.audit)`` list every keyword with its default. Bad input raises only
``ReaderError`` (actsync_ros.io), ``CorpusError`` or ``ConfigError`` (actsync_ros.core), all
subclasses of ``CoreError``.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

from ._version import __version__

__all__ = ["load", "audit", "__version__"]

if TYPE_CHECKING:
    from .api import load
    from .core.audit import audit


def __getattr__(name: str) -> Any:
    # The real functions, imported on first use so that `import actsync_ros` stays light
    # (no numpy, h5py or scipy until they are needed).
    if name == "load":
        from .api import load as _load  # every reader, composed in one place

        return _load
    if name == "audit":
        from .core.audit import audit as _audit

        return _audit
    raise AttributeError(f"module 'actsync_ros' has no attribute {name!r}")
