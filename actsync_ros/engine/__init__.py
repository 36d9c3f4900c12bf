"""Engines that audit a corpus where its files are: ``local`` (this process, optionally a
process pool) and ``ray`` (a local Ray runtime or a cluster). Both compute the same report
as `core.audit.audit` on the loaded corpus (see `core.stats` and docs/scale.md)."""
from __future__ import annotations

from .driver import EngineOptions, Shard, audit_inputs, audit_shards, engine_summary

__all__ = ["EngineOptions", "Shard", "audit_inputs", "audit_shards", "engine_summary",
           "ENGINES"]

ENGINES = ("local", "ray")
