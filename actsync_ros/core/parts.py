"""Repair by parts: each run of constant shift, each session or each channel by its own shift.

`plan_parts` turns an audit into one offset per episode and action dimension: the parts the
user asked for (``segment``: the report's runs of constant shift, ``session``: each session
audited on its own; optionally ``channel``: each channel of a part by its own shift), each
repaired only when its own verdict is ``repair``, or, with ``force``, whenever it has an
estimate (any verdict but ``abstain``); clean parts keep their labels. `relabel_actions`
applies such offsets to one episode (integer offsets: the rows a_{t+r}; real offsets: the
linear interpolation between the two neighbouring rows, ``--subframe``).
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .audit import audit
from .config import AuditConfig
from .corpus import Corpus, Episode
from .errors import ConfigError, CorpusError
from .report import AuditReport

__all__ = ["PartsPlan", "plan_parts", "PART_KINDS"]

FloatArray = NDArray[np.float64]
PART_KINDS = ("segment", "session")


class PartsPlan(NamedTuple):
    offsets: dict[str, FloatArray]      # episode id -> one offset per action dimension
    parts: list[dict[str, Any]]         # provenance: every part, repaired or not, and why

    @property
    def repaired(self) -> list[dict[str, Any]]:
        return [p for p in self.parts if p["repaired"]]


def _repair_shift(rep: AuditReport, shift: float) -> float:
    """A part's shift as a repair shift (relative to a declared offset on target data)."""
    if rep.action_model == "target" and rep.expected_shift is not None:
        return shift - rep.expected_shift
    return shift


def _part(name: str, kind: str, episodes: Sequence[Episode], dims: Sequence[int],
          rep: AuditReport | None, shift: int, sub: float | None, confidence: float,
          decision: str, force: bool, subframe: bool, why: str = "") -> dict[str, Any]:
    real = sub if subframe and sub is not None else None
    value = float(real) if real is not None else float(shift)
    if rep is not None:
        value = _repair_shift(rep, value)
    if decision == "clean":
        ok, note = False, "clean: labels kept"
    elif decision == "repair":
        ok, note = True, "its own verdict is repair"
    elif decision == "abstain":
        ok, note = False, "abstain: no estimate to repair by, labels kept" + (
            f" ({why})" if why else "")
    elif force:
        ok, note = True, f"its own verdict is {decision}; repaired because of --force"
    else:
        ok, note = False, f"its own verdict is {decision}: labels kept (add --force to repair)"
    ok = ok and value != 0
    return {"part": name, "kind": kind,
            "episodes": [episodes[0].episode_id, episodes[-1].episode_id] if episodes else [],
            "n_episodes": len(episodes), "action_dims": list(dims), "shift": int(shift),
            "shift_subframe": None if sub is None else round(float(sub), 3),
            "confidence": round(float(confidence), 6), "decision": decision,
            "repair_offset": round(value, 3) if ok else 0.0, "repaired": bool(ok),
            "why": note}


def plan_parts(corpus: Corpus, report: AuditReport, config: AuditConfig, *,
               by: str | None, per_channel: bool, force: bool, subframe: bool) -> PartsPlan:
    """Offsets per episode and dimension for a repair by parts (see the module text). ``by``:
    ``segment``, ``session`` or None (the whole corpus as one part, with ``per_channel``)."""
    if by is not None and by not in PART_KINDS:
        raise ConfigError(f"parts are segments or sessions, not {by!r}")
    eps = list(corpus.episodes)
    width = int(eps[0].actions.shape[1]) if eps else 0
    groups: list[tuple[str, str, list[Episode], AuditReport | None, dict[str, Any]]] = []
    if by == "segment":
        segs = report.segments or ()
        for i, s in enumerate(segs):
            a, b = int(s["episodes"][0]), int(s["episodes"][1]) + 1
            groups.append((f"segment {i}", "segment", eps[a:b], None, dict(s)))
    elif by == "session":
        parts = corpus.by_session()
        for sid, sub in parts.items():
            groups.append((f"session {sid}", "session", list(sub.episodes), None, {}))
    else:
        groups.append(("corpus", "corpus", eps, report, {}))
    offsets: dict[str, FloatArray] = {e.episode_id: np.zeros(width) for e in eps}
    out: list[dict[str, Any]] = []
    cfg = dataclasses.replace(config, action_model=report.action_model)
    for name, kind, members, rep, seg in groups:
        if not members:
            continue
        if rep is None and (kind == "session" or per_channel):
            try:
                rep = audit(corpus.subset(members), config=cfg)
            except CorpusError as err:
                out.append(_part(name, kind, members, range(width), None, 0, None, 0.0,
                                 "abstain", force, subframe, str(err)))
                continue
        if per_channel and rep is not None and rep.channels:
            for ch in rep.channels:
                dims = [int(d) for d in ch["action_dims"]]
                p = _part(f"{name} / {ch['name']}", kind, members, dims, rep,
                          int(ch["shift"]), ch.get("shift_subframe"), ch["confidence"],
                          ch["decision"], force, subframe)
                out.append(p)
                for e in members:
                    offsets[e.episode_id][dims] = p["repair_offset"]
            continue
        if seg and rep is None:
            real = _segment_subframe(corpus, members, cfg) if subframe else None
            p = _part(name, kind, members, range(width), report, int(seg["shift"]), real,
                      float(seg["confidence"]), str(seg["decision"]), force, subframe)
        else:
            assert rep is not None
            p = _part(name, kind, members, range(width), rep, rep.shift, rep.shift_subframe,
                      rep.confidence, rep.decision, force, subframe)
        out.append(p)
        for e in members:
            offsets[e.episode_id][:] = p["repair_offset"]
    return PartsPlan(offsets, out)


def _segment_subframe(corpus: Corpus, members: list[Episode], cfg: AuditConfig
                      ) -> float | None:
    try:
        return audit(corpus.subset(members), config=cfg).shift_subframe
    except CorpusError:
        return None
