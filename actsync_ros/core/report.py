"""Typed audit results; the JSON report is built from them at the edge (``to_dict``)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple

from .search import Search

__all__ = ["Decision", "ShiftScore", "SessionEstimate", "AuditReport", "SCHEMA", "with_engine"]

SCHEMA = "actsync.audit/1"
Decision = Literal["clean", "repair", "inspect", "warn", "abstain"]


class ShiftScore(NamedTuple):
    shift: int
    score: float | None


class SessionEstimate(NamedTuple):
    id: str
    n_episodes: int
    shift: int | None
    confidence: float | None


@dataclass(frozen=True)
class AuditReport:
    inputs: tuple[str, ...]
    estimator: str
    max_shift: int
    n_episodes: int
    n_samples: int
    period_s: float | None
    shift: int
    confidence: float
    decision: Decision
    reasons: tuple[str, ...]
    scores: tuple[ShiftScore, ...]
    sessions: tuple[SessionEstimate, ...]
    sessions_agree: bool
    coupling: float | None = None
    n_pairs: int = 0
    tau: float = 0.10
    extras: dict[str, Any] = field(default_factory=dict)
    action_model: str = "delta"                   # delta | target (auto is resolved)
    action_model_reason: str = ""                 # why (auto says what it compared)
    max_shift_s: float | None = None              # the search range in seconds
    expected_shift: int | None = None             # declared offset (frames) decisions are
                                                  # relative to, target data only
    channels: tuple[dict[str, Any], ...] = ()     # per dimension group (arms, hands, ...)
    shift_subframe: float | None = None           # the repair shift as a real number of frames
    shift_interval: tuple[float, float] | None = None  # 95 %, resampling whole episodes
    stability: float | None = None                # share of resamples whose integer pick is shift
    subframe: dict[str, Any] = field(default_factory=dict)  # how shift_subframe was found
    segments: tuple[dict[str, Any], ...] = ()     # runs of constant shift, collection order
    confidence_paper: float | None = None         # the paper's gap to the second-best shift
    search: Search | None = None                  # how far the shift search looked

    @property
    def repair_shift(self) -> int:
        """The shift a repair writes: the estimate, relative to a declared expected offset."""
        if self.action_model == "target" and self.expected_shift is not None:
            return int(self.shift - self.expected_shift)
        return int(self.shift)

    @property
    def shift_s(self) -> float | None:
        return None if self.period_s is None else round(self.shift * self.period_s, 9)

    @property
    def repairable(self) -> bool:
        return self.decision == "repair"

    def to_dict(self) -> dict[str, Any]:
        def num(x: float | None, nd: int = 6) -> float | None:
            return None if x is None else round(float(x), nd)

        out: dict[str, Any] = {
            "schema": SCHEMA,
            "inputs": list(self.inputs),
            "estimator": self.estimator,
            "max_shift": self.max_shift,
            "n_episodes": self.n_episodes,
            "n_samples": self.n_samples,
            "period_s": self.period_s,
            "shift": int(self.shift),
            "shift_s": self.shift_s,
            "confidence": num(self.confidence),
            "confidence_paper": num(self.confidence_paper),
            "decision": self.decision,
            "reasons": list(self.reasons),
            "scores": [{"shift": s.shift, "score": num(s.score, 9)} for s in self.scores],
            "sessions": [{"id": s.id, "n_episodes": s.n_episodes, "shift": s.shift,
                          "confidence": num(s.confidence)} for s in self.sessions],
            "sessions_agree": self.sessions_agree,
            "coupling": num(self.coupling),
            "n_pairs": self.n_pairs,
            "tau": self.tau,
            "action_model": self.action_model,
            "action_model_reason": self.action_model_reason,
            "max_shift_s": self.max_shift_s,
            "expected_shift": self.expected_shift,
        }
        out["shift_subframe"] = num(self.shift_subframe, 3)
        out["shift_interval"] = (None if self.shift_interval is None
                                 else [num(self.shift_interval[0], 3),
                                       num(self.shift_interval[1], 3)])
        out["stability"] = num(self.stability, 3)
        if self.subframe:
            out["subframe"] = dict(self.subframe)
        out["segments"] = [dict(s) for s in self.segments]
        out["search"] = None if self.search is None else self.search.to_dict()
        if self.channels:
            out["channels"] = [dict(c) for c in self.channels]
        out.update(self.extras)
        return out

    def summary(self) -> str:
        """A short human verdict, a few lines."""
        per = f", period {self.period_s:.3f} s" if self.period_s else ""
        sec = f" ({self.shift_s:+.3f} s)" if self.shift_s is not None else ""
        lines = [
            f"{self.n_episodes} episodes, {self.n_samples} steps{per}; "
            f"estimator {self.estimator}, shifts searched -{self.max_shift}..{self.max_shift}"
            + (f" (widened from ±{self.search.initial_max_shift})"
               if self.search is not None and self.search.widened else ""),
            f"estimated repair shift {self.shift:+d} frames{sec}, "
            f"confidence {self.confidence:.3f}"
            + ("" if self.confidence_paper is None
               else f" (paper's gap to the second best {self.confidence_paper:.3f})"),
        ]
        if self.shift_subframe is not None:
            iv = ("" if self.shift_interval is None else
                  f" (95% {self.shift_interval[0]:+.2f}..{self.shift_interval[1]:+.2f})")
            st = "" if self.stability is None else f", stability {self.stability:.2f}"
            lines.append(f"sub-frame shift {self.shift_subframe:+.2f} frames{iv}{st}")
        if len(self.segments) > 1:
            lines.append("latency changes: " + ", ".join(
                f"episodes {s['episodes'][0]}-{s['episodes'][1]} {s['shift']:+d}"
                for s in self.segments))
        if len(self.sessions) > 1:
            parts = [f"{s.id}: {'?' if s.shift is None else f'{s.shift:+d}'}"
                     for s in self.sessions]
            lines.append("sessions " + ("agree" if self.sessions_agree else "DISAGREE")
                         + " (" + ", ".join(parts) + ")")
            names = self.extras.get("input_meta", {}).get("session_names") or ()
            moved = [n["session"] for n in names
                     if isinstance(n, dict) and n.get("named_by") != "file stem"]
            if moved:  # say why these sessions are not named by the file stem
                lines.append("sessions named by path where input file stems collide: "
                             + ", ".join(moved))
        if self.action_model != "delta":
            exp = ("" if self.expected_shift is None
                   else f", expected shift {self.expected_shift:+d}")
            lines.append(f"action model {self.action_model}{exp}")
        for i, c in enumerate(self.channels):
            lines.append(f"channel {c['name']} (dims {_dims(c['action_dims'])}): shift "
                         f"{c['shift']:+d}, confidence {c['confidence']:.3f}, {c['decision']}"
                         + (" (the top level)" if i == 0 else ""))
        lines.append(f"decision: {self.decision.upper()}")
        lines.extend(f"  - {r}" for r in self.reasons)
        return "\n".join(lines)


def with_engine(report: AuditReport, engine: dict[str, Any],
                episodes: list[dict[str, Any]] | None = None) -> AuditReport:
    """The report with the engine that computed it (``engine``: name, workers, cache hits and
    misses) and, when asked for, one row per episode (``episodes``). Inputs skipped as
    unreadable are listed by the engine in ``input_meta.skipped``."""
    import dataclasses

    extras = {**report.extras, "engine": dict(engine)}
    if episodes is not None:
        extras["episodes"] = list(episodes)
    return dataclasses.replace(report, extras=extras)


def _dims(dims: list[int]) -> str:
    """0-13 for a run, else a comma list."""
    if dims and dims == list(range(dims[0], dims[-1] + 1)):
        return f"{dims[0]}-{dims[-1]}" if len(dims) > 1 else str(dims[0])
    return ",".join(map(str, dims))
