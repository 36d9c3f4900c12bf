"""The paper's audit-side experiments as functions of in-memory corpora.

Each section takes ``corpora`` (task name -> clean Corpus whose episodes carry both
``robot0_eef_pos`` and ``robot0_gripper_qpos``), a seed and size knobs, and returns a JSON-ready
dict. Sizes default to the paper's case counts; tests run them at toy size.
"""
from __future__ import annotations

import dataclasses
import statistics
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from ..core import (AuditConfig, AuditReport, Corpus, action_noise, audit, build_design,
                    circular_shift, fractional_delay, jittered_delay, label_shift, make_estimator,
                    make_rng, mix_sessions, repair, reverse_actions, select_shift)

__all__ = ["SECTIONS", "GRID_OFFSETS", "eef_only", "with_gripper"]

GRID_OFFSETS = (-4, -3, -2, -1, 1, 2, 3, 4)
EEF = ("robot0_eef_pos",)
EEF_GRIP = ("robot0_eef_pos", "robot0_gripper_qpos")
Progress = Callable[[str], None]


def eef_only(c: Corpus) -> Corpus:
    return dataclasses.replace(c, state_keys=EEF)


def with_gripper(c: Corpus) -> Corpus:
    return dataclasses.replace(c, state_keys=EEF_GRIP)


def _subsample(c: Corpus, n: int, rng: np.random.Generator) -> Corpus:
    n = min(n, c.n_episodes)
    idx = np.sort(rng.choice(c.n_episodes, size=n, replace=False))
    return c.subset([c.episodes[i] for i in idx])


def _estimate(c: Corpus, estimator: str = "ridge", **params: Any) -> tuple[int, float, np.ndarray]:
    design = build_design(c)
    known = {f.name for f in dataclasses.fields(AuditConfig)}
    cfg = AuditConfig(estimator=estimator, **{k: v for k, v in params.items() if k in known})
    est = make_estimator(estimator, **cfg.estimator_params()).fit(design, cfg.max_shift)
    sel = select_shift(est.shifts_, est.scores_)
    if sel is None:
        return 0, 0.0, est.scores_
    return sel.shift, sel.confidence, est.scores_


def _rate(xs: Iterable[bool]) -> float:
    xs = list(xs)
    return round(sum(xs) / len(xs), 4) if xs else float("nan")


def _quiet(_: str) -> None:
    pass


# --- shift grid (Table II) -------------------------------------------------------------------

ESTIMATOR_SETTINGS: dict[str, tuple[str, tuple[str, ...], dict[str, Any]]] = {
    "ridge_eef": ("ridge", EEF, {}),
    "ridge_eef_gripper": ("ridge", EEF_GRIP, {}),
    "correlation": ("correlation", EEF, {}),
    "insample": ("insample", EEF, {}),
    "vote": ("vote", EEF, {}),
    "random": ("random", EEF, {}),
}


def shift_grid(corpora: Mapping[str, Corpus], seed: int = 0, offsets: Sequence[int] = GRID_OFFSETS,
               subsample_sizes: Sequence[int] = (10, 50), progress: Progress = _quiet
               ) -> dict[str, Any]:
    cases = []
    for task, c in corpora.items():
        zero = {}  # each estimator's own estimate on the unshifted data
        for name, (est, keys, params) in ESTIMATOR_SETTINGS.items():
            extra = {"seed": seed + 1000 * 10} if est == "random" else {}
            zero[name] = _estimate(dataclasses.replace(c, state_keys=keys), est, **params,
                                   **extra)[0]
        for k in offsets:
            shifted = label_shift(c, k)
            row: dict[str, Any] = {"task": task, "label_shift": k, "expected": -k}
            for name, (est, keys, params) in ESTIMATOR_SETTINGS.items():
                cc = dataclasses.replace(shifted, state_keys=keys)
                extra = {"seed": seed + 1000 * (k + 10)} if est == "random" else {}
                r, conf, _ = _estimate(cc, est, **params, **extra)
                row[name] = {"shift": r, "confidence": round(conf, 4),
                             "unshifted": zero[name]}
            for n in subsample_sizes:
                rng = make_rng(seed, 11, n, abs(k), int(k > 0), len(task))
                r, conf, _ = _estimate(eef_only(_subsample(shifted, n, rng)))
                row[f"demos_{n}"] = {"shift": r, "confidence": round(conf, 4)}
            cases.append(row)
            progress(f"shift grid {task} k={k:+d}: ridge_eef {row['ridge_eef']['shift']:+d}")
    names = [*ESTIMATOR_SETTINGS, *(f"demos_{n}" for n in subsample_sizes)]
    summary = {name: {"exact": _rate(c[name]["shift"] == c["expected"] for c in cases),
                      "within1": _rate(abs(c[name]["shift"] - c["expected"]) <= 1 for c in cases)}
               for name in names}
    for name in ESTIMATOR_SETTINGS:  # exact relative to the estimator's own unshifted answer
        summary[name]["relative_exact"] = _rate(
            c[name]["shift"] - c[name]["unshifted"] == c["expected"] for c in cases)
    curves = {}
    for task, c in corpora.items():
        _, _, sc = _estimate(eef_only(label_shift(c, 4)))
        curves[task] = {"shifts": list(range(-10, 11)),
                        "scores": [None if not np.isfinite(x) else round(float(x), 6)
                                   for x in sc]}
    clean = []
    for task, c in corpora.items():
        rep = audit(eef_only(c))
        clean.append({"task": task, "shift": rep.shift, "confidence": round(rep.confidence, 4),
                      "decision": rep.decision})
    return {
        "shift_grid": {"cases": len(cases), "offsets": list(offsets),
                       "estimators": {k: v for k, v in summary.items()
                                      if not k.startswith("demos_")},
                       "subsamples": {k: v for k, v in summary.items() if k.startswith("demos_")},
                       "rows": cases},
        "score_curves": curves,
        "clean_full": {"cases": len(clean), "zero": sum(r["shift"] == 0 for r in clean),
                       "clean_decisions": sum(r["decision"] == "clean" for r in clean),
                       "rows": clean},
    }


# --- wrong-direction repair --------------------------------------------------------------------

def wrong_direction(corpora: Mapping[str, Corpus], k: int = 4, **_: Any) -> dict[str, Any]:
    """Label MSE against the oracle on the steps every variant keeps."""
    rows = []
    for task, c in corpora.items():
        shifted = label_shift(c, k)
        errs: dict[str, list[float]] = {"no_repair": [], "expected": [], "opposite": []}
        for e_orig, e_bad in zip(c.episodes, shifted.episodes):
            a, b = e_orig.actions, e_bad.actions        # b[t] = a[t+k], t in [0, T-k)
            T = len(a)
            t = np.arange(2 * k, T - 2 * k)            # valid for every variant
            errs["no_repair"].append(float(np.mean((b[t] - a[t]) ** 2)))
            errs["expected"].append(float(np.mean((b[t - k] - a[t]) ** 2)))
            errs["opposite"].append(float(np.mean((b[t + k] - a[t]) ** 2)))
        m = {name: float(np.mean(v)) for name, v in errs.items()}
        rows.append({"task": task, "label_shift": k, **{n: round(v, 5) for n, v in m.items()},
                     "expected_ranks_first": m["expected"] < min(m["no_repair"], m["opposite"])})
    return {"wrong_direction": {
        "cases": len(rows), "expected_first": sum(r["expected_ranks_first"] for r in rows),
        "mean_mse_no_repair": round(float(np.mean([r["no_repair"] for r in rows])), 5),
        "mean_mse_opposite": round(float(np.mean([r["opposite"] for r in rows])), 5),
        "mean_mse_expected": round(float(np.mean([r["expected"] for r in rows])), 5),
        "rows": rows}}


# --- negative controls ------------------------------------------------------------------------

def _kept(c: Corpus, tau: float) -> tuple[bool, Any]:
    rep = audit(c, config=AuditConfig(tau=tau, abstain_confidence=min(0.05, tau)))
    return rep.decision in ("repair", "inspect", "clean"), rep


def negative_controls(corpora: Mapping[str, Corpus], seed: int = 0, per_task: int = 60,
                      demos: int = 100, progress: Progress = _quiet) -> dict[str, Any]:
    rows = []
    for task, c in corpora.items():
        for i in range(per_task):
            rng = make_rng(seed, 21, i, len(task))
            sub = eef_only(_subsample(c, demos, rng))
            kind = "circular" if i % 2 == 0 else "reversed"
            bad = circular_shift(sub, rng) if kind == "circular" else reverse_actions(sub)
            k05, _ = _kept(bad, 0.05)
            k10, rep = _kept(bad, 0.10)
            rows.append({"task": task, "kind": kind, "shift": rep.shift,
                         "confidence": round(rep.confidence, 4), "decision": rep.decision,
                         "kept_tau_0.05": k05, "kept_tau_0.10": k10})
        progress(f"negative controls {task}: {per_task} cases")
    return {"negative_controls": {
        "cases": len(rows), "kept_tau_0.05": sum(r["kept_tau_0.05"] for r in rows),
        "abstain_tau_0.10": sum(not r["kept_tau_0.10"] for r in rows),
        "by_kind": {kind: {"cases": sum(r["kind"] == kind for r in rows),
                           "abstain_tau_0.10": sum(r["kind"] == kind and not r["kept_tau_0.10"]
                                                   for r in rows)}
                    for kind in ("circular", "reversed")},
        "max_confidence": round(max((r["confidence"] for r in rows), default=0.0), 4),
        "rows": rows}}


# --- clean stress (Table VII) -----------------------------------------------------------------

def clean_stress(corpora: Mapping[str, Corpus], seed: int = 0, per_task: int = 400,
                 demos: int = 100, small_sizes: Sequence[int] = (10, 25, 50),
                 small_per_task: int = 200, progress: Progress = _quiet) -> dict[str, Any]:
    def run(n_demos: int, count: int, stream: int) -> list[dict[str, Any]]:
        out = []
        for task, c in corpora.items():
            for i in range(count):
                rng = make_rng(seed, stream, n_demos, i, len(task))
                sub = eef_only(_subsample(c, n_demos, rng))
                r, conf, _ = _estimate(sub)
                out.append({"task": task, "demos": n_demos, "shift": r, "confidence": conf})
            progress(f"clean stress {task}: {count} x {n_demos} demos")
        return out

    def table(rows: list[dict[str, Any]]) -> dict[str, Any]:
        out: dict[str, Any] = {"cases": len(rows),
                               "exact_zero": _rate(r["shift"] == 0 for r in rows),
                               "largest_repair": max(abs(r["shift"]) for r in rows)}
        for tau in (0.0, 0.05, 0.10):
            kept = [r for r in rows if r["confidence"] >= tau]
            out[f"tau_{tau:.2f}"] = {
                "kept": len(kept), "coverage": _rate(r["confidence"] >= tau for r in rows),
                "exactness": _rate(r["shift"] == 0 for r in kept) if kept else None,
                "largest_repair": max((abs(r["shift"]) for r in kept), default=0)}
        return out

    full = run(demos, per_task, 31)
    small = []
    for n in small_sizes:
        small += run(n, small_per_task, 32)
    return {"clean_stress": {"demos": demos, **table(full),
                             "small": {str(n): table([r for r in small if r["demos"] == n])
                                       for n in small_sizes},
                             "small_all": table(small)}}


# --- sessions --------------------------------------------------------------------------------

def sessions(corpora: Mapping[str, Corpus], seed: int = 0,
             offsets: Sequence[int] = (-4, -2, -1, 1, 2, 4), progress: Progress = _quiet
             ) -> dict[str, Any]:
    rows = []
    for task, c in corpora.items():
        c = eef_only(c)
        half = c.n_episodes // 2
        a, b = c.subset(c.episodes[:half]), c.subset(c.episodes[half:])
        for k in offsets:
            rep = audit(mix_sessions({"s1": label_shift(a, k), "s2": label_shift(b, k)}))
            rows.append({"task": task, "kind": "homogeneous", "label_shift": k,
                         "shift": rep.shift, "decision": rep.decision,
                         "exact": rep.shift == -k, "abstain": rep.decision == "abstain"})
            for shifted_first in (True, False):
                parts = ({"shifted": label_shift(a, k), "clean": b} if shifted_first
                         else {"clean": a, "shifted": label_shift(b, k)})
                rep = audit(mix_sessions(parts))
                sess = {s.id: s.shift for s in rep.sessions}
                rows.append({"task": task, "kind": "mixed", "label_shift": k,
                             "shift": rep.shift, "decision": rep.decision,
                             "session_shifts": sess,
                             "conflicting": not rep.sessions_agree,
                             "abstain": rep.decision == "abstain"})
        progress(f"sessions {task}")
    hom = [r for r in rows if r["kind"] == "homogeneous"]
    mix = [r for r in rows if r["kind"] == "mixed"]
    return {"sessions": {"homogeneous": len(hom),
                         "homogeneous_exact": sum(r["exact"] for r in hom),
                         "mixed": len(mix), "mixed_abstain": sum(r["abstain"] for r in mix),
                         "mixed_conflicting": sum(r["conflicting"] for r in mix), "rows": rows}}


# --- robustness ------------------------------------------------------------------------------

FRACTIONAL = tuple(s * d for d in (0.25, 0.5, 0.75, 1.25, 1.5, 1.75, 2.25, 2.5, 2.75,
                                   3.25, 3.5, 3.75) for s in (-1, 1))


def _round(x: float | None, nd: int = 4) -> float | None:
    return None if x is None else round(float(x), nd)


def _subframe_row(rep: AuditReport, truth: float, clean: float | None) -> dict[str, Any]:
    """The audit's sub-frame answer on a probe whose ideal repair shift is ``truth``: its error,
    whether its interval covers the truth, and both again relative to the clean corpus's own
    sub-frame estimate ``clean`` (robosuite's response offset makes that estimate non-zero)."""
    sf, iv = rep.shift_subframe, rep.shift_interval
    c = 0.0 if clean is None else clean
    return {
        "audit_shift": rep.shift, "decision": rep.decision, "shift_subframe": _round(sf),
        "interval": None if iv is None else [_round(iv[0]), _round(iv[1])],
        "stability": _round(rep.stability), "segments": len(rep.segments),
        "segment_runs": [[*sg["episodes"], sg["shift"]] for sg in rep.segments]
        if len(rep.segments) > 1 else [],
        "subframe_error": None if sf is None else _round(abs(sf - truth)),
        "covers": iv is not None and iv[0] <= truth <= iv[1],
        "relative_subframe_error": None if sf is None else _round(abs(sf - c - truth)),
        "covers_relative": iv is not None and iv[0] - c <= truth <= iv[1] - c,
    }


def _median(xs: Iterable[float | None]) -> float | None:
    vals = [x for x in xs if x is not None]
    return round(float(np.median(vals)), 4) if vals else None


def _subframe_summary(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Medians of the sub-frame errors, interval coverage and width over probe rows."""
    widths = [r["interval"][1] - r["interval"][0] for r in rows if r["interval"] is not None]
    return {"median_abs_error": _median(r["subframe_error"] for r in rows),
            "median_relative_error": _median(r["relative_subframe_error"] for r in rows),
            "within_0.25": sum(r["subframe_error"] is not None and r["subframe_error"] <= 0.25
                               for r in rows),
            "covers": sum(r["covers"] for r in rows),
            "covers_relative": sum(r["covers_relative"] for r in rows),
            "median_interval_width": _median(widths),
            "no_estimate": sum(r["shift_subframe"] is None for r in rows),
            "decisions": {d: sum(r["decision"] == d for r in rows)
                          for d in sorted({r["decision"] for r in rows})}}


def robustness(corpora: Mapping[str, Corpus], seed: int = 0,
               noise_levels: Sequence[float] = (0.02, 0.05, 0.1, 0.15, 0.2), noise_seeds: int = 2,
               fractional: Sequence[float] = FRACTIONAL,
               jitter_amplitudes: Sequence[float] = (0.5, 1.0, 1.5),
               jitter_seeds: int = 3, split_seeds: int = 50, offsets: Sequence[int] = GRID_OFFSETS,
               progress: Progress = _quiet) -> dict[str, Any]:
    out: dict[str, Any] = {}
    eef = {t: eef_only(c) for t, c in corpora.items()}
    # Gaussian action noise on +4
    rows = []
    for task, c in eef.items():
        shifted = label_shift(c, 4)
        for lvl in noise_levels:
            for s in range(noise_seeds):
                r, _, _ = _estimate(action_noise(shifted, lvl, make_rng(seed, 41, s, len(task))))
                rows.append({"task": task, "noise": lvl, "seed": s, "shift": r, "exact": r == -4})
    out["noise"] = {"cases": len(rows), "exact": sum(r["exact"] for r in rows), "rows": rows}
    progress("robustness: noise")
    # fractional delays: the integer estimate (the paper's probe) and the audit's sub-frame
    # estimate with its interval; the ideal repair shift of a delay d is -d
    clean = {}
    for task, c in eef.items():
        rep = audit(c, seed=seed)
        clean[task] = {"shift": rep.shift, "shift_subframe": _round(rep.shift_subframe),
                       "interval": None if rep.shift_interval is None
                       else [_round(x) for x in rep.shift_interval],
                       "decision": rep.decision}
    offset = {t: v["shift_subframe"] for t, v in clean.items()}
    rows = []
    for task, c in eef.items():
        for d in fractional:
            delayed = fractional_delay(c, d)
            r, _, _ = _estimate(delayed)
            err = abs(r + d)
            rows.append({"task": task, "delay": d, "shift": r, "abs_error": err,
                         "nearest": r in (-int(np.floor(d)), -int(np.ceil(d)))
                         if abs(d - round(d)) == 0.5 else r == -int(round(d)),
                         **_subframe_row(audit(delayed, seed=seed), -d, offset[task])})
    out["fractional"] = {"cases": len(rows), "within1": sum(r["abs_error"] <= 1 for r in rows),
                         "median_abs_error": float(np.median([r["abs_error"] for r in rows])),
                         "nearest_integer": sum(r["nearest"] for r in rows),
                         "subframe": _subframe_summary(rows),
                         "subframe_by_sign": {
                             sign: _subframe_summary([r for r in rows if (r["delay"] > 0) == pos])
                             for sign, pos in (("positive", True), ("negative", False))
                             if any((r["delay"] > 0) == pos for r in rows)},
                         "clean": clean, "rows": rows}
    progress("robustness: fractional delays")
    # jittered delays: the same, against the mean delay; the change-point search should see
    # one run (the delay varies within episodes, its mean does not change between them)
    rows = []
    for task, c in eef.items():
        for kind in ("sine", "random"):
            for mean in (-4.0, 4.0):
                for amp in jitter_amplitudes:
                    for s in range(jitter_seeds):
                        rng = make_rng(seed, 43, s, int(amp * 10), int(mean), len(task), len(kind))
                        jittered = jittered_delay(c, mean, amp, rng, kind=kind)
                        r, _, _ = _estimate(jittered)
                        rows.append({"task": task, "kind": kind, "mean": mean, "amplitude": amp,
                                     "seed": s, "shift": r, "exact": r == -int(mean),
                                     "within1": abs(r + mean) <= 1,
                                     **_subframe_row(audit(jittered, seed=seed), -mean,
                                                     offset[task])})
    out["jitter"] = {"cases": len(rows), "within1": sum(r["within1"] for r in rows),
                     "exact": sum(r["exact"] for r in rows),
                     "subframe": _subframe_summary(rows),
                     "multi_segment": sum(r["segments"] > 1 for r in rows), "rows": rows}
    progress("robustness: jittered delays")
    # split seeds over the grid
    shifted = {(t, k): label_shift(c, k) for t, c in eef.items() for k in offsets}
    hits = []
    for s in range(split_seeds):
        for (_task, k), c in shifted.items():
            r, _, _ = _estimate(c, seed=s)
            hits.append(r + k)
        if s % 10 == 9:
            progress(f"robustness: split seeds {s + 1}/{split_seeds}")
    out["split_seeds"] = {"seeds": split_seeds, "cases": len(hits),
                          "within1": sum(abs(h) <= 1 for h in hits),
                          "exactness": _rate(h == 0 for h in hits)}
    # loss / regularisation sweep
    rows, misses = [], []
    for alpha in (1e-4, 1e-2, 1.0):
        for delta in (0.5, 1.0, 2.0):
            for (task, k), c in shifted.items():
                r, _, _ = _estimate(c, alpha=alpha, huber_delta=delta)
                rows.append(r == -k)
                if r != -k:
                    misses.append({"task": task, "label_shift": k, "alpha": alpha,
                                   "huber_delta": delta, "shift": r})
    out["sweep"] = {"cases": len(rows), "exact": sum(rows), "misses": misses,
                    "grid": {"alpha": [1e-4, 1e-2, 1.0], "huber_delta": [0.5, 1.0, 2.0]}}
    rows, misses = [], []
    for pct in (50.0, 60.0, 70.0):
        for (task, k), c in shifted.items():
            r, _, _ = _estimate(c, motion_percentile=pct)
            rows.append(r == -k)
            if r != -k:
                misses.append({"task": task, "label_shift": k, "percentile": pct, "shift": r})
    out["motion_filter"] = {"cases": len(rows), "exact": sum(rows), "misses": misses,
                            "percentiles": [50, 60, 70]}
    progress("robustness: sweeps")
    return {"robustness": out}


# --- chunking --------------------------------------------------------------------------------

def _chunks(actions: np.ndarray, H: int) -> np.ndarray:
    T = len(actions)
    if T < H:
        return np.empty((0, H * actions.shape[1]))
    idx = np.arange(T - H + 1)[:, None] + np.arange(H)[None, :]
    return actions[idx].reshape(T - H + 1, -1)


def _chunk_predictor_mse(train: Sequence[tuple[np.ndarray, np.ndarray]],
                         test: Sequence[tuple[np.ndarray, np.ndarray]], alpha: float = 1e-2
                         ) -> float:
    X = np.concatenate([x for x, _ in train])
    Y = np.concatenate([y for _, y in train])
    mu, sd = X.mean(0), X.std(0) + 1e-9
    Xs = np.column_stack([(X - mu) / sd, np.ones(len(X))])
    W = np.linalg.solve(Xs.T @ Xs + alpha * np.eye(Xs.shape[1]), Xs.T @ Y)
    Xt = np.concatenate([x for x, _ in test])
    Yt = np.concatenate([y for _, y in test])
    pred = np.column_stack([(Xt - mu) / sd, np.ones(len(Xt))]) @ W
    return float(np.mean((pred - Yt) ** 2))


def chunking(corpora: Mapping[str, Corpus], seed: int = 0, k: int = 4,
             horizons: Sequence[int] = (4, 8, 16, 32), predictor_horizon: int = 8,
             progress: Progress = _quiet) -> dict[str, Any]:
    out: dict[str, Any] = {"label_shift": k, "horizons": {}}
    for H in horizons:
        equal, mse, n = True, [], 0
        for c in corpora.values():
            shifted = label_shift(c, k)
            fixed = repair(shifted, -k)
            for e0, eb, ef in zip(c.episodes, shifted.episodes, fixed.episodes):
                T = e0.n_steps
                oracle = _chunks(e0.actions[k:T - k], H)      # the repaired steps' true labels
                rep = _chunks(ef.actions, H)
                bad = _chunks(eb.actions[k:T - k], H)         # corrupted labels, same steps
                equal &= bool(np.array_equal(rep, oracle))
                if len(oracle):
                    mse.append(float(np.mean((bad - oracle) ** 2)) * len(oracle))
                    n += len(oracle)
        out["horizons"][str(H)] = {"repaired_equals_oracle": equal, "chunks": n,
                                   "corrupted_mse": round(sum(mse) / max(n, 1), 5)}
    # A small linear chunk predictor from the current state to the next H actions.
    pred = {}
    H = predictor_horizon
    for task, c in corpora.items():
        keys = c.state_keys
        rng = make_rng(seed, 61, len(task))
        order = rng.permutation(c.n_episodes)
        n_tr = int(0.7 * c.n_episodes)
        shifted = label_shift(c, k)
        fixed = repair(shifted, -k)
        data: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {"clean": [], "repaired": [],
                                                                 "corrupted": []}
        oracle_test = []
        for j, i in enumerate(order):
            e0, eb, ef = c.episodes[i], shifted.episodes[i], fixed.episodes[i]
            T = e0.n_steps
            s = e0.state_matrix(keys)[k:T - k]
            for name, acts in (("clean", e0.actions[k:T - k]), ("repaired", ef.actions),
                               ("corrupted", eb.actions[k:T - k])):
                y = _chunks(acts, H)
                if len(y) and j < n_tr:
                    data[name].append((s[:len(y)], y))
            y = _chunks(e0.actions[k:T - k], H)
            if len(y) and j >= n_tr:
                oracle_test.append((s[:len(y)], y))
        pred[task] = {name: round(_chunk_predictor_mse(d, oracle_test), 5)
                      for name, d in data.items()}
        progress(f"chunking {task}")
    out["predictor"] = {"horizon": H, "model": "ridge from state features to the next "
                        f"{H} actions, 70/30 demo split, MSE against oracle chunks", "tasks": pred}
    return {"chunking": out}


# --- runtime ---------------------------------------------------------------------------------

def runtime(corpora: Mapping[str, Corpus], seed: int = 0, repeats: int = 5,
            small_repeats: int = 20, progress: Progress = _quiet) -> dict[str, Any]:
    from .reference import reference_scores

    full, small, ref = [], [], []
    for task, c in corpora.items():
        c = eef_only(label_shift(c, 4))
        audit(c)
        for _ in range(repeats):
            t0 = time.perf_counter()
            audit(c)
            full.append(time.perf_counter() - t0)
        for i in range(small_repeats):
            sub = _subsample(c, 10, make_rng(seed, 71, i))
            t0 = time.perf_counter()
            audit(sub)
            small.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        reference_scores(c)
        ref.append(time.perf_counter() - t0)
        progress(f"runtime {task}")
    return {"runtime": {"full_dataset_s": round(statistics.median(full), 4),
                        "ten_demo_s": round(statistics.median(small), 4),
                        "reference_full_dataset_s": round(statistics.median(ref), 4),
                        "full_dataset_cases": len(full), "ten_demo_cases": len(small)}}


SECTIONS: dict[str, Callable[..., dict[str, Any]]] = {
    "grid": shift_grid,
    "wrong-direction": wrong_direction,
    "negative-controls": negative_controls,
    "clean-stress": clean_stress,
    "sessions": sessions,
    "robustness": robustness,
    "chunking": chunking,
    "runtime": runtime,
}


# --- real human demonstrations ---------------------------------------------------------------

HUMAN_DIR = "../shared/data/robosuite-human-demos"
HUMAN_TASKS = ("lift", "stack", "pick-place", "nut-assembly", "door")


def human(corpora: Mapping[str, Corpus] | None = None, seed: int = 0,
          offsets: Sequence[int] = GRID_OFFSETS, data_dir: str = HUMAN_DIR,
          tasks: Sequence[str] = HUMAN_TASKS, progress: Progress = _quiet) -> dict[str, Any]:
    """Relative recovery on the shared real teleoperation demos: end-effector positions by
    forward kinematics, 60-step pseudo-episodes; a label shift k must move the estimate by
    exactly -k from the unshifted estimate. (``corpora`` is unused: these are raw files.)"""
    from pathlib import Path

    from ..api import load

    rows, per_task = [], {}
    for task in tasks:
        path = Path(data_dir) / f"{task}.hdf5"
        if not path.exists():
            continue
        c = load(path)
        r0 = audit(c, seed=seed)
        got = []
        for k in offsets:
            rk = audit(label_shift(c, k), seed=seed)
            got.append(rk.shift - r0.shift == -k)
            rows.append({"task": task, "label_shift": k, "clean_shift": r0.shift,
                         "shift": rk.shift, "relative_exact": rk.shift - r0.shift == -k,
                         "relative_within1": abs(rk.shift - r0.shift + k) <= 1,
                         "decision": rk.decision})
        per_task[task] = {"episodes": c.n_episodes, "clean_shift": r0.shift,
                          "clean_confidence": round(r0.confidence, 4),
                          "clean_decision": r0.decision, "exact": sum(got), "cases": len(got)}
        progress(f"human {task}: clean {r0.shift:+d}, relative exact {sum(got)}/{len(got)}")
    return {"human": {"cases": len(rows), "exact": sum(r["relative_exact"] for r in rows),
                      "within1": sum(r["relative_within1"] for r in rows), "tasks": per_task,
                      "chunk": 60, "rows": rows}}


SECTIONS["human"] = human
