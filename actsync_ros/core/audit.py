"""The audit: shift search per corpus and per session, then the decision ladder."""
from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray
from threadpoolctl import ThreadpoolController

from .action_models import (ACTION_MODELS, ActionGroup, action_groups, expected_frames,
                            group_corpus, group_state_keys, resolve_max_shift,
                            target_compatible)
from .channels import GRIPPER
from .conditioned import ConditionedEstimator
from .config import AuditConfig
from .corpus import Corpus
from .design import ShiftDesign, build_design, shift_grid
from .echo import Echo, echo_entries, echo_note, find_echoes, in_channel, only_echoes_reason
from .echo import without_echoes
from .errors import ConfigError, CorpusError
from .estimators import (InSampleLagEstimator, RidgeHuberEstimator, ShiftEstimator,
                         make_estimator)
from .evidence import EpisodeLosses, Subframe, episode_costs, pick_counts, subframe, vertex
from .finegrid import fine_column, fine_fits, fine_width
from .pseudo import pseudo_episodes
from .report import AuditReport, Decision, SessionEstimate, ShiftScore
from .search import Search, peak, peak_confidence, select_shift, widen_steps
from .segments import MIN_RUN, Run, best_split, find_runs
from .stats import RidgeFit, RidgeParams, fit_design

__all__ = ["audit", "estimate", "Estimate", "decide", "estimate_of", "on_edge", "search"]


class Estimate(NamedTuple):
    shifts: NDArray[np.int64]
    scores: NDArray[np.float64]
    shift: int
    confidence: float
    coupling: float | None
    n_pairs: int
    action_model: str = "delta"
    model_reason: str = ""
    evidence: EpisodeLosses | None = None     # per-episode losses (ridge), for the intervals
    explained: float | None = None            # held-out gain over the arm's own motion alone
                                              # (the model with the previous state change as
                                              # covariate), what ``auto`` ranks models by
    confidence_paper: float | None = None     # the paper's relative gap to the second best
    peak: tuple[int, int] | None = None       # the estimate's own peak [lo, hi] (search.py)


class Fits:
    """One corpus's design and its ridge fits so far, per set of parameters: a search that
    widens its range fits only the shifts it adds (`core.stats.fit_design`'s ``known``)."""

    def __init__(self, corpus: Corpus) -> None:
        self.corpus = corpus
        self._design: ShiftDesign | None = None
        self.ridge: dict[RidgeParams, RidgeFit] = {}

    @property
    def design(self) -> ShiftDesign:
        if self._design is None:
            self._design = build_design(self.corpus)
        return self._design


def estimate(corpus: Corpus, config: AuditConfig, fits: Fits | None = None
             ) -> Estimate | None:
    """Score every shift for one corpus; None when it has too few episodes to split. The
    action model ``auto`` is resolved here (``core/action_models.py``). ``fits``: the
    corpus's design and earlier fits, kept between the estimates of a widening search."""
    if corpus.n_episodes < config.min_episodes:
        return None
    held = fits if fits is not None and fits.corpus is corpus else Fits(corpus)
    return choose_model(corpus, config, lambda m: _fit(held.design, config, m, held))


def choose_model(corpus: Corpus, config: AuditConfig, fit: Callable[[str], Estimate]
                 ) -> Estimate:
    """The estimate under the configured action model, or, for ``auto``, under the model
    that explains the data better; ``fit(model)`` scores every shift under one model (here
    on a design in memory, in ``engine`` shard by shard)."""
    model = config.action_model
    if model == "target" and config.estimator != "ridge":
        raise ConfigError(f"the target action model needs the ridge estimator, not "
                          f"{config.estimator}")
    if model != "auto":
        return fit(model)._replace(
            action_model=model, model_reason=f"action model {model} as configured")
    ok, why = target_compatible(corpus)
    if not ok or config.estimator != "ridge":
        why = why if not ok else f"estimator {config.estimator} has only the delta model"
        return fit("delta")._replace(
            action_model="delta", model_reason=f"auto: delta ({why})")
    fits = {"target": fit("target"), "delta": fit("delta")}

    def explained(m: str) -> float | None:
        e = fits[m]
        return e.explained if e.explained is not None else e.coupling

    def usable(m: str) -> bool:
        x = explained(m)
        return x is not None and x >= config.min_coupling

    # Same named dims: a position target per joint. The model whose actions explain more of
    # the held-out state change beyond the arm's own motion wins; confidence decides only
    # between models that both explain enough (usable) and explain it equally; target on a
    # tie. (Coupling against a baseline without that motion flatters the delta model on
    # absolute targets: its actions-only part gains 0.25-0.34 over the mean on G1's arms and
    # on a slow 30 fps arm, where its momentum model gains under 0.02.)
    rank = {m: (usable(m), round(explained(m) or -1.0, 3),
                fits[m].confidence if usable(m) else 0.0) for m in fits}
    pick = "target" if rank["target"] >= rank["delta"] else "delta"

    def fmt(m: str) -> str:
        x = explained(m)
        return (f"{m} coupling {'n/a' if x is None else f'{x:.3f}'} confidence "
                f"{fits[m].confidence:.3f}")

    return fits[pick]._replace(
        action_model=pick, model_reason=f"auto: {pick} ({why}; {fmt('target')}, {fmt('delta')})")


def _fit(design: ShiftDesign, config: AuditConfig, model: str, fits: Fits | None = None
         ) -> Estimate:
    """Every shift scored under one action model: the ridge fit (`core/stats.py`; with
    ``fits``, the shifts an earlier fit of the same parameters covers are not refit) or a
    baseline estimator."""
    if config.estimator == "ridge":
        params = RidgeParams.from_config(config, model)
        fit = fit_design(design, shift_grid(config.max_shift), params,
                         known=None if fits is None else fits.ridge.get(params))
        if fits is not None:
            fits.ridge[params] = fit
        return estimate_of(fit, fit.n_pairs, config.seed)
    est = make_estimator(config.estimator, **config.estimator_params())
    est.fit(design, config.max_shift)
    n_pairs = int((design.pair_mask(0) & design.motion_mask(config.motion_percentile)).sum())
    return estimate_of(est, n_pairs, config.seed)


def estimate_of(est: RidgeFit | ShiftEstimator | ConditionedEstimator, n_pairs: int,
                seed: int | None) -> Estimate:
    """The `Estimate` of a fit: the pick, both confidences (`core/search.py`) and the
    coupling (the ridge fit's own, `RidgeFit.coupling_at`; else the gain of the best score
    over the estimator's ``baseline_``). The ridge fit's per-episode evidence gives the
    gate's confidence and the peak around the pick."""
    sel = select_shift(est.shifts_, est.scores_)
    if sel is None:
        return Estimate(est.shifts_, est.scores_, 0, 0.0, None, n_pairs)
    coupling = explained = None
    evidence: EpisodeLosses | None = None
    if isinstance(est, RidgeHuberEstimator) and not isinstance(est, InSampleLagEstimator):
        est = est.fit_  # the in-sample baseline keeps its own scores and has no ridge fit
    if isinstance(est, RidgeFit):  # several models: the best coupling any shows at the pick
        coupling, explained = est.coupling_at(sel.shift), est.explained_at(sel.shift)
        evidence = est.episode_losses_
    elif est.baseline_ is not None and np.isfinite(est.baseline_) and est.baseline_ > 0:
        coupling = float(1.0 - sel.best / est.baseline_)
    confidence, lo, hi = sel.confidence, sel.shift, sel.shift
    if evidence is not None:
        picked = pick_counts(est.shifts_, evidence, seed=seed)
        lo, hi = peak(est.shifts_, sel.shift, picked)
        confidence = peak_confidence(est.shifts_, est.scores_, sel.shift, picked)
    return Estimate(est.shifts_, est.scores_, sel.shift, confidence, coupling, n_pairs,
                    evidence=evidence, explained=explained, confidence_paper=sel.confidence,
                    peak=(lo, hi))


def on_edge(est: Estimate, max_shift: int) -> bool:
    """Whether the estimate, or the peak around it, reaches the edge of the range ±K."""
    lo, hi = est.peak or (est.shift, est.shift)
    return bool(np.isfinite(est.scores).any()) and (min(lo, est.shift) <= -max_shift
                                                   or max(hi, est.shift) >= max_shift)


def _spans_range(est: Estimate, max_shift: int) -> bool:
    """Whether the peak around the estimate reaches both edges of ±K (a flat curve)."""
    lo, hi = est.peak or (est.shift, est.shift)
    return lo <= -max_shift and hi >= max_shift


def _fmt_shift(s: SessionEstimate) -> str:
    return f"{s.id} {s.shift:+d} (confidence {s.confidence:.2f})"


def decide(est: Estimate | None, corpus: Corpus, config: AuditConfig,
           sessions: list[SessionEstimate], sessions_agree: bool,
           runs: Sequence[Run] = (), widened: bool = False) -> tuple[Decision, list[str]]:
    """The deployment rule as a ladder; the first rung that applies decides. ``runs``: the
    runs of constant shift when the latency changes during collection. ``widened``: the
    search widened the range as far as it goes (``search``)."""
    n = corpus.n_episodes
    unusable = corpus.meta.get("unusable") if n == 0 else None
    if isinstance(unusable, list) and unusable:
        return "abstain", [f"nothing usable: {why}" for why in unusable]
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
    sec = (f" ({config.max_shift * corpus.period_s:.2f} s)" if corpus.period_s else "")
    if widened and _spans_range(est, config.max_shift):
        # after widening, resamples still pick shifts at both ends: no lag is identified
        # anywhere in the range, and a wider one would not change that (G1's hands, whose
        # state rarely moves); a range the user fixed keeps the edge rung's advice to widen
        return "abstain", [f"no shift stands out anywhere in ±{config.max_shift}{sec}: "
                           f"resampled held-out demos pick shifts from one end of the range to "
                           f"the other, and the actions explain {est.coupling or 0.0:.3f} of the "
                           f"held-out state change; actions may not drive this state"]
    if on_edge(est, config.max_shift):
        return "abstain", [f"estimate {est.shift:+d} (range ±{config.max_shift}{sec}) at the "
                           f"search edge: widen with --max-shift-s (or --max-shift), or "
                           f"inspect the logs"]
    if len(runs) > 1:
        return "inspect", [_changed(runs, corpus)]
    if est.coupling is not None and est.coupling < config.min_coupling:
        return "abstain", [f"weak action-state coupling: the best shift explains "
                           f"{est.coupling:.3f} of the held-out state change "
                           f"(need {config.min_coupling:.2f}); actions may not drive this state"]
    if est.confidence < config.abstain_confidence:
        return "abstain", [f"confidence {est.confidence:.3f} below "
                           f"{config.abstain_confidence:.2f}: no shift stands out"]
    if est.action_model == "target":
        expected = expected_frames(config, corpus.period_s)
        if expected is None:
            return _target_without_expected(est, corpus, config)
        lo, hi = est.peak or (est.shift, est.shift)
        d, rel = _relative_decision(est._replace(shift=est.shift - expected,
                                                 peak=(lo - expected, hi - expected)),
                                    corpus, config)
        return d, [f"relative to the expected shift {expected:+d} (estimate {est.shift:+d}): "
                   + r for r in rel] if rel else []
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


def _changed(runs: Sequence[Run], corpus: Corpus) -> str:
    eps = getattr(corpus, "episodes", None) or ()

    def at(k: int) -> str:
        return f"episode {k}" + (f" ({eps[k].episode_id})" if k < len(eps) and
                                 eps[k].episode_id else "")

    parts = ", ".join(f"{r.shift:+d} on episodes {r.start}-{r.stop - 1} (confidence "
                      f"{r.confidence:.2f})" for r in runs)
    where = ", ".join(at(r.start) for r in runs[1:])
    return (f"latency changes during collection, at {where}: shift {parts}; not repaired "
            f"as a whole: repair each part with repair --per-segment, or inspect the logs")


def _target_without_expected(est: Estimate, corpus: Corpus, config: AuditConfig
                             ) -> tuple[Decision, list[str]]:
    """Absolute targets with no declared offset: a real arm reaches a target some frames
    after it is commanded, and the audit cannot tell that response from a logging delay, so
    the best verdict is ``inspect``; nothing is rewritten on its own."""
    sec = (f" ({est.shift * corpus.period_s:+.3f} s)" if corpus.period_s else "")
    why = (f"absolute position targets: the estimate {est.shift:+d} frames{sec} may be the "
           f"robot's own response, not a logging delay, so target data is never rewritten "
           f"automatically; declare the expected offset with --expected-shift N (or "
           f"--expected-shift-s S) to judge relative to it")
    n = corpus.n_episodes
    if est.confidence < config.tau:
        return "warn", [f"confidence {est.confidence:.3f} below tau {config.tau:.2f}", why]
    if n < config.low_data_episodes:
        return "warn", [f"low data ({n} episodes < {config.low_data_episodes})", why]
    return "inspect", [why + ", or repair a reviewed shift with --shift N --force"]


def _relative_decision(est: Estimate, corpus: Corpus, config: AuditConfig
                       ) -> tuple[Decision, list[str]]:
    """The ladder's lower rungs (after the abstain checks) on a relative estimate."""
    ok_sessions: list[SessionEstimate] = []
    base = dataclasses.replace(config, expected_shift=None, expected_shift_s=None)
    return decide(est._replace(action_model="delta"), corpus, base, ok_sessions, True)


def _audit_groups(corpus: Corpus, cfg: AuditConfig, groups: list[ActionGroup]
                  ) -> AuditReport:
    """Audit each channel on its own; the first (the arm) is the top level, every one is a
    channel of the report. A gripper channel (an absolute open/close target) is audited with
    the state-conditioned model when the estimator is ridge. A channel whose own data cannot
    be audited (a state feature missing or not finite, episodes too short) is reported as
    abstaining with the reason, and the others are still audited."""
    corpus.validate(cfg.max_shift)
    base = dataclasses.replace(cfg, channels=None)
    reports: list[AuditReport] = []
    for i, g in enumerate(groups):
        # one kind of action per dataset: the other channels use the top level's model
        top_model = reports[0].action_model if reports else cfg.action_model
        gcfg = base if i == 0 else dataclasses.replace(
            base, expected_shift=None, expected_shift_s=None,
            action_model=top_model if top_model in ACTION_MODELS else cfg.action_model)
        try:
            sub = group_corpus(corpus, g)
            if g.kind == GRIPPER and cfg.estimator == "ridge":
                reports.append(_audit_conditioned(sub, gcfg))
            else:
                reports.append(_audit(sub, gcfg))
        except CorpusError as err:
            reports.append(_abstained(corpus, gcfg, f"channel {g.name}: {err}"))
    channels = tuple({"name": g.name, "action_dims": list(g.action_dims),
                      "state_keys": list(group_state_keys(corpus, g)),
                      "state_dims": list(g.state_dims),
                      "shift": r.shift, "shift_subframe": (None if r.shift_subframe is None
                                                           else round(r.shift_subframe, 3)),
                      "shift_s": r.shift_s,
                      "confidence": round(float(r.confidence), 6), "decision": r.decision,
                      "confidence_paper": (None if r.confidence_paper is None
                                           else round(float(r.confidence_paper), 6)),
                      "coupling": None if r.coupling is None else round(float(r.coupling), 6),
                      "action_model": r.action_model, "reasons": list(r.reasons),
                      "search": None if r.search is None else r.search.to_dict()}
                     for g, r in zip(groups, reports))
    top = reports[0]
    extras = dict(top.extras)
    echo = [x for g, r in zip(groups, reports)
            for x in in_channel(r.extras.get("echo", ()), g.name, g.action_dims, g.state_dims)]
    extras.pop("echo", None)
    if echo:
        extras["echo"] = echo
    if corpus.meta:
        extras["input_meta"] = dict(corpus.meta)
    return dataclasses.replace(top, channels=channels, extras=extras)


def _abstained(corpus: Corpus, cfg: AuditConfig, why: str) -> AuditReport:
    """The report of a channel that could not be audited: abstain, with the reason."""
    rep = report_of(None, [], corpus, cfg, inputs=corpus.inputs,
                    n_episodes=corpus.n_episodes, n_samples=corpus.n_samples,
                    period_s=corpus.period_s, meta=corpus.meta)
    return dataclasses.replace(rep, decision="abstain", reasons=(why,))


def _conditioned_estimate(corpus: Corpus, cfg: AuditConfig) -> Estimate | None:
    """The state-conditioned model's estimate for a gripper channel (``core/conditioned.py``);
    None when there are too few episodes to split."""
    if corpus.n_episodes < cfg.min_episodes:
        return None
    est = ConditionedEstimator(alpha=cfg.gripper_alpha, delta=cfg.gripper_huber_delta,
                               train_frac=cfg.train_frac, seed=cfg.seed,
                               n_splits=cfg.n_splits)
    est.fit(build_design(corpus), cfg.max_shift)
    why = ("gripper channel: state-conditioned model (the command interacting with the "
           "gripper state and its previous change)")
    return estimate_of(est, est.n_informative_, cfg.seed)._replace(
        action_model="conditioned", model_reason=why)


def _audit_conditioned(corpus: Corpus, cfg: AuditConfig) -> AuditReport:
    """A gripper channel audited with the state-conditioned model, per corpus and per
    session, then decided by the same ladder (the steps that count are those within the
    search range of a command change)."""
    corpus.validate(cfg.max_shift)
    est = _conditioned_estimate(corpus, cfg)
    sessions = _session_estimates(corpus, est, lambda sub: _conditioned_estimate(sub, cfg))
    rep = report_of(est, sessions, corpus, cfg, inputs=corpus.inputs,
                    n_episodes=corpus.n_episodes, n_samples=corpus.n_samples,
                    period_s=corpus.period_s, meta=corpus.meta)
    if est is not None and est.n_pairs < cfg.min_pairs:
        rep = dataclasses.replace(rep, reasons=(
            f"too little usable data: {est.n_pairs} steps lie within {cfg.max_shift} of a "
            f"change of the gripper command, need at least {cfg.min_pairs} (a command that "
            f"never changes cannot be dated)",))
    return rep


def _may_group_by_lag(corpus: Corpus, cfg: AuditConfig) -> bool:
    """Paired target dimensions whose names do not say what they drive (``q0``, ``q1``...):
    they may still answer with different delays (an arm and a hand)."""
    return ("group" not in corpus.meta and cfg.action_model != "delta"
            and cfg.estimator == "ridge" and corpus.n_episodes >= cfg.min_episodes
            and int(corpus.episodes[0].actions.shape[1]) >= 2
            and target_compatible(corpus)[0])


def _audit_by_lag(corpus: Corpus, cfg: AuditConfig) -> AuditReport:
    """Audit all dimensions together; when that is not confident, estimate each dimension
    alone, and group the confident ones around the shift they show most confidently (summed
    confidence; the main group, the top level) apart from the rest."""
    whole_corpus = dataclasses.replace(corpus, meta={**corpus.meta, "group": "all"})
    whole = _audit(whole_corpus, cfg, screened=True)
    if whole.confidence >= cfg.tau:
        return dataclasses.replace(whole, extras={**whole.extras,
                                                  "input_meta": dict(corpus.meta)})
    width = int(corpus.episodes[0].actions.shape[1])
    per: list[tuple[int, int, float]] = []
    tcfg = dataclasses.replace(cfg, action_model="target")
    for j in range(width):
        try:
            e = estimate(group_corpus(corpus, ActionGroup(f"dim{j}", (j,), (j,))), tcfg)
        except CorpusError:
            e = None
        if e is not None and e.confidence >= cfg.abstain_confidence \
                and (e.coupling or 0.0) >= cfg.min_coupling:
            per.append((j, e.shift, e.confidence))
    if not per:
        return whole
    weight: dict[int, float] = {}  # the shift most confidently shown, summed over dims
    for _, r, c in per:
        weight[r] = weight.get(r, 0.0) + c
    mode = min(weight, key=lambda r: (-weight[r], abs(r), r))
    main = tuple(j for j, r, _ in per if abs(r - mode) <= 1)
    rest = tuple(j for j in range(width) if j not in main)
    if not rest or len(main) < 1:
        return whole
    rep = _audit_groups(corpus, cfg, [ActionGroup("main", main, main),
                                      ActionGroup("other", rest, rest)])
    note = (f"dimensions grouped by their own response delay (their names do not say what "
            f"they drive): dims {', '.join(map(str, main))} answer at {mode:+d} and are the "
            f"top level; audit the others separately")
    return dataclasses.replace(rep, reasons=(*rep.reasons, note))


def audit(corpus: Corpus, config: AuditConfig | None = None, **settings: Any) -> AuditReport:
    """Audit a corpus: search the repair shift, per corpus and per session, and decide.

    ``settings`` are `AuditConfig` fields by name; each overrides ``config`` (default
    ``AuditConfig()``, the values of ``config/audit.yaml``) and is checked by the config's
    own rules (`AuditConfig.from_mapping`); one given as None is left as configured:

    - ``max_shift`` (10): search repair shifts -K..K frames; ``max_shift_s`` (0.5 s) sets the
      range in seconds when the period is known, and an explicit ``max_shift`` overrides it.
    - ``estimator`` ("ridge"): ridge | insample | correlation | vote | random.
    - ``tau`` (0.10): confidence needed to inspect or repair; ``abstain_confidence`` (0.05):
      below it the audit abstains.
    - ``seed`` (0): seed of the demo-level train/held-out split; ``train_frac`` (0.7),
      ``n_splits`` (1).
    - ``action_model`` ("auto"): auto | delta | target; ``expected_shift`` /
      ``expected_shift_s`` (None): a declared offset the decision is relative to.
    - ridge estimator: ``alpha`` (0.01), ``huber_delta`` (1.0), ``motion_percentile`` (60),
      ``action_lags`` (0), ``state_covariate`` (False), ``velocity_covariate`` (True),
      ``ensemble`` (True).
    - the decision ladder: ``min_episodes`` (2), ``min_pairs`` (50), ``min_coupling`` (0.05),
      ``low_data_episodes`` (20), ``repair_min_episodes`` (100).

    Every other `AuditConfig` field may be given too. Raises `ConfigError` for an unknown
    setting or a value of the wrong type or range, `CorpusError` for a corpus the search
    cannot use (NaN/inf values, episodes no longer than the shift range, inconsistent
    shapes). Does no file I/O and no printing.
    """
    overrides = {k: v for k, v in settings.items() if v is not None}
    if config is not None and not isinstance(config, AuditConfig):
        raise ConfigError(f"config expects an AuditConfig, got {type(config).__name__}")
    if not isinstance(corpus, Corpus):
        raise CorpusError(f"audit expects a Corpus (from actsync_ros.load), got "
                          f"{type(corpus).__name__}")
    cfg = (AuditConfig.from_mapping(overrides, base=config) if overrides
           else (config or AuditConfig()))
    # The per-shift systems are tiny (d x d): BLAS threads only add contention there.
    with _blas().limit(limits=1, user_api="blas"):
        return _audit(corpus, cfg)


@functools.lru_cache(maxsize=1)
def _blas() -> ThreadpoolController:
    """The process's BLAS libraries, found once (looking them up takes milliseconds, a
    good part of a small audit)."""
    return ThreadpoolController()


def _audit(corpus: Corpus, cfg: AuditConfig, screened: bool = False) -> AuditReport:
    """`audit` with its configuration checked (each channel, the echo-free corpus and the
    dimension groups are audited through here as well). ``screened``: this corpus has been
    validated and has no echo within ``cfg.max_shift`` (the echo search is not repeated)."""
    k = resolve_max_shift(cfg, corpus.period_s)
    if k != cfg.max_shift:
        cfg = dataclasses.replace(cfg, max_shift=k)
    corpus = pseudo_episodes(corpus, cfg.min_episodes, cfg.max_shift)
    groups = action_groups(corpus, cfg.channels)
    if groups:
        return _audit_groups(corpus, cfg, groups)
    echoes = () if screened else find_echoes(corpus, cfg.max_shift)   # validates the corpus
    if echoes:
        return _audit_echoed(corpus, cfg, echoes)
    if _may_group_by_lag(corpus, cfg):
        return _audit_by_lag(corpus, cfg)   # (its corpus validated, without echoes)
    shortest = min((e.n_deltas for e in corpus.episodes), default=0)
    fits = Fits(corpus)
    est, cfg, searched = search(cfg, corpus.period_s, shortest,
                                lambda c: estimate(corpus, c, fits))
    if est is not None:  # sessions are audited with the model chosen for the whole corpus
        cfg = dataclasses.replace(cfg, action_model=est.action_model)

    sessions = _session_estimates(corpus, est, lambda sub: estimate(sub, cfg))
    detail, runs = _latency(corpus, cfg, est)
    return report_of(est, sessions, corpus, cfg, inputs=corpus.inputs,
                     n_episodes=corpus.n_episodes, n_samples=corpus.n_samples,
                     period_s=corpus.period_s, meta=corpus.meta, subframe=detail, runs=runs,
                     search=searched)


def search(cfg: AuditConfig, period_s: float | None, shortest: int,
           estimate_at: Callable[[AuditConfig], Estimate | None]
           ) -> tuple[Estimate | None, AuditConfig, Search]:
    """The estimate over the configured range (``cfg.max_shift``), widened while it is not
    settled: while the estimate lies on the edge of the range, or the actions explain too
    little of the state change (below ``min_coupling``) anywhere in it. The range doubles up
    to ``max_shift_cap_s`` (and to a quarter of the shortest episode, ``shortest`` state
    changes, so that every shift still pairs three quarters of each episode's steps);
    without a cap, or a known period and a range in seconds, it stays as configured.
    ``estimate_at(cfg)`` scores every shift of ``cfg.max_shift``. Returns the estimate, the
    configuration with the range it comes from, and the search (`core/search.py`)."""
    k0 = cfg.max_shift
    est = estimate_at(cfg)
    cap = k0
    if (cfg.max_shift_cap_s is not None and cfg.max_shift_s is not None
            and period_s is not None and period_s > 0):
        cap = max(k0, min(int(round(cfg.max_shift_cap_s / period_s)), shortest // 4))
    for k in widen_steps(k0, cap):
        if est is None or not _unsettled(est, cfg):
            break
        cfg = dataclasses.replace(cfg, max_shift=k)
        est = estimate_at(cfg)
    edge = est is not None and on_edge(est, cfg.max_shift)
    return est, cfg, Search(k0, cfg.max_shift, cfg.max_shift != k0, edge)


def _unsettled(est: Estimate, cfg: AuditConfig) -> bool:
    """On the edge of the range searched, or weakly coupled at its best shift."""
    if on_edge(est, cfg.max_shift):
        return True
    x = est.explained if est.explained is not None else est.coupling
    return x is not None and x < cfg.min_coupling


def _audit_echoed(corpus: Corpus, cfg: AuditConfig, echoes: Sequence[Echo]) -> AuditReport:
    """State dimensions that copy a command (``core/echo.py``) are left out of the fit and
    listed as ``echo``; a state made only of echoes abstains."""
    rest = without_echoes(corpus, echoes)
    if rest is None:
        rep = _abstained(corpus, cfg, only_echoes_reason(echoes))
    else:
        rep = _audit(rest, cfg)
        rep = dataclasses.replace(rep, reasons=(*rep.reasons, echo_note(echoes)))
    extras = {**rep.extras, "echo": echo_entries(echoes)}
    if corpus.meta:
        extras["input_meta"] = dict(corpus.meta)
    return dataclasses.replace(rep, extras=extras)


def _session_estimates(corpus: Corpus, est: Estimate | None,
                       estimate_of: Callable[[Corpus], Estimate | None]
                       ) -> list[SessionEstimate]:
    """Each session's estimate: the corpus's own when there is one session, else
    ``estimate_of`` on each (None where a session is too small or unusable)."""
    parts = corpus.by_session()
    out: list[SessionEstimate] = []
    for sid, sub in parts.items():
        e = est
        if len(parts) > 1:
            try:
                e = estimate_of(sub)
            except CorpusError:
                e = None
        out.append(SessionEstimate(sid, sub.n_episodes, None if e is None else e.shift,
                                   None if e is None else e.confidence))
    return out


class _Part(NamedTuple):
    """A run of constant shift and its own audit (None for the whole corpus)."""

    run: Run
    estimate: Estimate | None
    decision: Decision
    reasons: tuple[str, ...]


def _latency(corpus: Corpus, cfg: AuditConfig, est: Estimate | None
             ) -> tuple[Subframe | None, list[_Part]]:
    """The sub-frame estimate with its interval, and the runs of constant shift (one run
    when the latency does not change)."""
    if est is None or est.evidence is None:
        return None, []
    fine = _fine_fits(corpus, cfg, est)
    sub = subframe(est.shifts, est.shift, est.evidence, fine, seed=cfg.seed)
    whole = Run(0, corpus.n_episodes, est.shift, est.confidence)
    fits: dict[tuple[int, int], Estimate | None] = {}
    fixed = dataclasses.replace(cfg, action_model=est.action_model)

    def audit_run(a: int, b: int) -> tuple[int, float] | None:
        try:
            e = estimate(corpus.subset(corpus.episodes[a:b]), fixed)
        except CorpusError:
            e = None
        fits[(a, b)] = e
        if e is None:
            return None
        # A change needs each run sharp on its own (the paper's gap as well as the gate's):
        # two runs whose best shifts sit in one broad peak are not evidence of a change (a
        # delay jittered within episodes split 19 of 108 corpora on the gate's alone, 2 before).
        return e.shift, min(e.confidence, e.confidence if e.confidence_paper is None
                            else e.confidence_paper)

    # Had every run of a change passed the coupling floor on its own, the whole corpus would
    # show at least about half of it at the longer run's shift; below that, one side of any
    # change is too weakly coupled to be dated, so no run is searched for (G1's hands,
    # coupling 0.012: their flat curve set off the screen below, a quarter of the audit).
    if est.coupling is not None and est.coupling < cfg.min_coupling / 2:
        return sub, []
    # The held-out episodes screen for a change; every episode's evidence (the training
    # rows scored too) only when they suggest one.
    screen = best_split(episode_costs(est.evidence), est.shifts, 0, corpus.n_episodes,
                        MIN_RUN)
    if screen is None or screen[1] == screen[2]:
        return sub, []
    runs = find_runs(episode_costs(est.evidence.complete()), est.shifts, whole, audit_run,
                     cfg.tau)
    if len(runs) == 1:
        return sub, []
    parts = []
    for r in runs:
        e = fits.get((r.start, r.stop))
        part = corpus.subset(corpus.episodes[r.start:r.stop])
        one = [SessionEstimate("segment", part.n_episodes, r.shift, r.confidence)]
        d, why = decide(e, part, fixed, one, True)
        parts.append(_Part(r, e, d, tuple(why)))
    return sub, parts


def _fine_fits(corpus: Corpus, cfg: AuditConfig, est: Estimate
               ) -> list[tuple[float, EpisodeLosses]] | None:
    """Where every episode carries its state re-gridded between the commands
    (``Episode.substates``), one fit per fraction of a frame (``core/finegrid.py``)."""
    n_sub = fine_width(corpus)
    if n_sub is None:
        return None
    return fine_fits(est, cfg, n_sub, lambda j, c: _fit(
        build_design(fine_column(corpus, j)), c, est.action_model))


def report_of(est: Estimate | None, sessions: list[SessionEstimate], corpus: Corpus,
              cfg: AuditConfig, *, inputs: tuple[str, ...], n_episodes: int, n_samples: int,
              period_s: float | None, meta: Mapping[str, Any] | None,
              subframe: Subframe | None = None, runs: Sequence[Any] = (),
              search: Search | None = None) -> AuditReport:
    """The decision on an estimate and its per-session estimates, as a report (the sizes
    given apart from ``corpus``: the sharded engine never holds the whole corpus).
    ``subframe`` and ``runs`` (`_latency`) add the sub-frame estimate and the runs of
    constant shift; without them the sub-frame estimate is the parabola vertex of the
    score curve, with no interval. ``search``: how far the search looked (default: the
    configured range, not widened)."""
    confident = {s.shift for s in sessions
                 if s.shift is not None and (s.confidence or 0) >= cfg.abstain_confidence}
    agree = len(confident) <= 1
    if search is None and est is not None:
        search = Search(cfg.max_shift, cfg.max_shift, False, on_edge(est, cfg.max_shift))
    decision, reasons = decide(est, corpus, cfg, sessions, agree,
                               [p.run for p in runs], widened=bool(search and search.widened))
    if subframe is None and est is not None:
        v = vertex(est.shifts.astype(np.float64), est.scores)
        subframe = Subframe(v, None, None, "parabola through the control-rate scores", 0.0)
    segments = _segments(runs, est, corpus, decision, period_s)
    scores: tuple[ShiftScore, ...]
    if est is None:
        scores = tuple(ShiftScore(int(r), None) for r in range(-cfg.max_shift, cfg.max_shift + 1))
    else:
        scores = tuple(ShiftScore(int(r), float(s) if np.isfinite(s) else None)
                       for r, s in zip(est.shifts, est.scores))
    return AuditReport(
        inputs=inputs, estimator=cfg.estimator, max_shift=cfg.max_shift,
        n_episodes=n_episodes, n_samples=n_samples, period_s=period_s,
        shift=0 if est is None else est.shift,
        confidence=0.0 if est is None else est.confidence,
        confidence_paper=None if est is None else est.confidence_paper,
        search=search,
        decision=decision, reasons=tuple(reasons), scores=scores, sessions=tuple(sessions),
        sessions_agree=agree, coupling=None if est is None else est.coupling,
        n_pairs=0 if est is None else est.n_pairs, tau=cfg.tau,
        extras={"input_meta": dict(meta)} if meta else {},
        action_model=cfg.action_model if est is None else est.action_model,
        action_model_reason="" if est is None else est.model_reason,
        max_shift_s=None if period_s is None else round(cfg.max_shift * period_s, 9),
        expected_shift=_expected_or_none(cfg, corpus),
        shift_subframe=None if subframe is None else subframe.shift_subframe,
        shift_interval=None if subframe is None else subframe.interval,
        stability=None if subframe is None else subframe.stability,
        subframe={} if subframe is None else {"method": subframe.method,
                                               "resolution": round(subframe.resolution, 3)},
        segments=segments)


def _segments(parts: Sequence[Any], est: Estimate | None, corpus: Corpus, decision: Decision,
              period_s: float | None) -> tuple[dict[str, Any], ...]:
    """The report's ``segments``: the runs of constant shift, or the whole corpus as one."""
    def ids(a: int, b: int) -> list[str] | None:
        eps = getattr(corpus, "episodes", None)
        if not eps or b > len(eps):
            return None
        return [eps[a].episode_id, eps[b - 1].episode_id]

    def entry(a: int, b: int, shift: int, conf: float, dec: str) -> dict[str, Any]:
        return {"episodes": [a, b - 1], "episode_ids": ids(a, b), "shift": int(shift),
                "shift_s": None if period_s is None else round(shift * period_s, 9),
                "confidence": round(float(conf), 6), "decision": dec}

    if parts:
        return tuple(entry(p.run.start, p.run.stop, p.run.shift, p.run.confidence,
                           p.decision) for p in parts)
    n = int(getattr(corpus, "n_episodes", 0) or 0)
    if est is None or n == 0:
        return ()
    return (entry(0, n, est.shift, est.confidence, decision),)


def _expected_or_none(cfg: AuditConfig, corpus: Corpus) -> int | None:
    try:
        return expected_frames(cfg, corpus.period_s)
    except ConfigError:
        return None

