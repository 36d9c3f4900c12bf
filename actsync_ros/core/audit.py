"""The audit: shift search per corpus and per session, then the decision ladder."""
from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from .config import AuditConfig
from .corpus import Corpus
from .design import build_design
from .errors import CorpusError
from .estimators import make_estimator
from .report import AuditReport, Decision, SessionEstimate, ShiftScore
from .search import select_shift

__all__ = ["audit", "estimate", "Estimate", "decide"]


class Estimate(NamedTuple):
    shifts: NDArray[np.int64]
    scores: NDArray[np.float64]
    shift: int
    confidence: float
    coupling: float | None
    n_pairs: int


def estimate(corpus: Corpus, config: AuditConfig) -> Estimate | None:
    """Score every shift for one corpus; None when it has too few episodes to split."""
    if corpus.n_episodes < config.min_episodes:
        return None
    design = build_design(corpus)
    est = make_estimator(config.estimator, **config.estimator_params())
    # The per-shift systems are tiny (d x d): BLAS threads only add contention there.
    with threadpool_limits(limits=1, user_api="blas"):
        est.fit(design, config.max_shift)
    sel = select_shift(est.shifts_, est.scores_)
    n_pairs = int((design.pair_mask(0) & design.motion_mask(config.motion_percentile)).sum())
    if sel is None:
        return Estimate(est.shifts_, est.scores_, 0, 0.0, None, n_pairs)
    coupling = None
    comps = getattr(est, "components_", None)
    if comps is not None:  # several models: the best coupling any of them shows at the estimate
        j = int(np.flatnonzero(est.shifts_ == sel.shift)[0])
        gains = [1.0 - c[j] / b for c, b in zip(comps, est.component_baselines_)  # type: ignore[attr-defined]
                 if np.isfinite(c[j]) and np.isfinite(b) and b > 0]
        coupling = float(max(gains)) if gains else None
    elif est.baseline_ is not None and np.isfinite(est.baseline_) and est.baseline_ > 0:
        coupling = float(1.0 - sel.best / est.baseline_)
    return Estimate(est.shifts_, est.scores_, sel.shift, sel.confidence, coupling, n_pairs)


def _fmt_shift(s: SessionEstimate) -> str:
    return f"{s.id} {s.shift:+d} (confidence {s.confidence:.2f})"


def decide(est: Estimate | None, corpus: Corpus, config: AuditConfig,
           sessions: list[SessionEstimate], sessions_agree: bool
           ) -> tuple[Decision, list[str]]:
    """The deployment rule as a ladder; the first rung that applies decides."""
    n = corpus.n_episodes
    if est is None:
        return "abstain", [f"too little usable data: {n} episode(s), the demo-level split "
                           f"needs at least {config.min_episodes}"]
    if est.n_pairs < config.min_pairs:
        return "abstain", [f"too little usable data: {est.n_pairs} high-motion steps, "
                           f"need at least {config.min_pairs}"]
    if not np.isfinite(est.scores).any():
        return "abstain", ["no shift could be scored: the training or the held-out demos of "
                           "the split have too few high-motion steps"]
    if not sessions_agree:
        confident = [s for s in sessions if s.shift is not None
                     and (s.confidence or 0) >= config.abstain_confidence]
        return "abstain", ["sessions disagree: " + ", ".join(_fmt_shift(s) for s in confident)
                           + "; audit and repair each session separately"]
    if est.coupling is not None and est.coupling < config.min_coupling:
        return "abstain", [f"weak action-state coupling: the best shift explains "
                           f"{est.coupling:.3f} of the held-out state change "
                           f"(need {config.min_coupling:.2f}); actions may not drive this state"]
    if est.confidence < config.abstain_confidence:
        return "abstain", [f"confidence {est.confidence:.3f} below "
                           f"{config.abstain_confidence:.2f}: no shift stands out"]
    if abs(est.shift) >= config.max_shift:
        return "abstain", [f"estimate {est.shift:+d} lies on the search boundary "
                           f"±{config.max_shift}; widen --max-shift or inspect the logs"]
    low_data = n < config.low_data_episodes
    if est.shift == 0:
        if low_data:
            return "warn", [f"zero shift on low data ({n} episodes < "
                            f"{config.low_data_episodes}): not conclusive"]
        return "clean", []
    if est.confidence < config.tau:
        return "warn", [f"shift {est.shift:+d} with confidence {est.confidence:.3f} below "
                        f"tau {config.tau:.2f}: reported, not rewritten"]
    if low_data:
        return "warn", [f"shift {est.shift:+d} on low data ({n} episodes < "
                        f"{config.low_data_episodes}): reported, not rewritten"]
    if n < config.repair_min_episodes:
        return "inspect", [f"confident shift {est.shift:+d} on {n} episodes (< "
                           f"{config.repair_min_episodes} for automatic repair): "
                           f"inspect before rewriting, or repair with --shift {est.shift} --force"]
    return "repair", [f"confident homogeneous shift {est.shift:+d} on {n} episodes: "
                      f"safe to repair"]


def audit(corpus: Corpus, max_shift: int | None = None, estimator: str | None = None,
          tau: float | None = None, seed: int | None = None,
          config: AuditConfig | None = None, **settings: Any) -> AuditReport:
    """Audit a corpus. Keyword options override ``config`` (default: ``AuditConfig()``).
    Does no file I/O and no printing."""
    overrides: dict[str, Any] = dict(settings)
    for k, v in (("max_shift", max_shift), ("estimator", estimator), ("tau", tau),
                 ("seed", seed)):
        if v is not None:
            overrides[k] = v
    cfg = (AuditConfig.from_mapping(overrides, base=config) if overrides
           else (config or AuditConfig()))
    corpus.validate(cfg.max_shift)
    est = estimate(corpus, cfg)

    parts = corpus.by_session()
    sessions: list[SessionEstimate] = []
    if len(parts) == 1:
        sid = next(iter(parts))
        sessions.append(SessionEstimate(sid, corpus.n_episodes,
                                        None if est is None else est.shift,
                                        None if est is None else est.confidence))
    else:
        for sid, sub in parts.items():
            try:
                e = estimate(sub, cfg)
            except CorpusError:
                e = None
            sessions.append(SessionEstimate(sid, sub.n_episodes,
                                            None if e is None else e.shift,
                                            None if e is None else e.confidence))
    confident = {s.shift for s in sessions
                 if s.shift is not None and (s.confidence or 0) >= cfg.abstain_confidence}
    agree = len(confident) <= 1
    decision, reasons = decide(est, corpus, cfg, sessions, agree)
    scores: tuple[ShiftScore, ...]
    if est is None:
        scores = tuple(ShiftScore(int(r), None) for r in range(-cfg.max_shift, cfg.max_shift + 1))
    else:
        scores = tuple(ShiftScore(int(r), float(s) if np.isfinite(s) else None)
                       for r, s in zip(est.shifts, est.scores))
    return AuditReport(
        inputs=corpus.inputs, estimator=cfg.estimator, max_shift=cfg.max_shift,
        n_episodes=corpus.n_episodes, n_samples=corpus.n_samples, period_s=corpus.period_s,
        shift=0 if est is None else est.shift,
        confidence=0.0 if est is None else est.confidence,
        decision=decision, reasons=tuple(reasons), scores=scores, sessions=tuple(sessions),
        sessions_agree=agree, coupling=None if est is None else est.coupling,
        n_pairs=0 if est is None else est.n_pairs, tau=cfg.tau,
        extras={"input_meta": dict(corpus.meta)} if corpus.meta else {})

