"""REPORT.md and plots from audit_eval.json, our figures beside the paper's."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from ..io import atomic_output

__all__ = ["write_report", "PAPER"]

# The paper's figures (../shared/paper/actsync-paper.txt, Sections III-IV, Tables II, VII,
# Appendix A), keyed like our results.
PAPER: dict[str, Any] = {
    "grid_cases": 21,
    "estimators": {"correlation": (0.952, 1.0), "insample": (1.0, 1.0), "vote": (0.857, 1.0),
                   "ridge_eef_gripper": (0.762, 1.0), "ridge_eef": (1.0, 1.0),
                   "random": (0.077, 0.231)},
    "subsamples": {"demos_10": (0.714, 1.0), "demos_50": (0.952, 1.0)},
    "clean_full": "3/3 zero",
    "wrong_direction": "expected first 3/3; MSE no repair 0.0695, opposite 0.1521",
    "negative_controls": "180 cases: kept 53/180 at tau 0.05, abstain 180/180 at tau 0.10",
    "clean_stress": "1200 cases: exact-zero 81.2%, no repair > 1 frame; tau 0.10 keeps "
                    "332/1200, all exact zero",
    "clean_small": "1800 cases (10/25/50 demos): tau 0.05 keeps 1099/1800, no repair > 1 frame",
    "sessions": "18/18 homogeneous exact, 36/36 mixed conflicting",
    "noise": "30/30 exact", "fractional": "72/72 within 1, median 0.5, nearest 49/72",
    "jitter": "108/108 within 1, exact 42/108",
    "fractional_subframe": "integer estimates only: median 0.5 frame; no interval",
    "jitter_subframe": "integer estimates only (exact 42/108); no interval, no change points",
    "split_seeds": "1050/1050 within 1, exactness 0.941",
    "sweep": "189/189 exact", "motion_filter": "63/63 exact",
    "chunking": "horizon 8 corrupted MSE 0.082 (26,873 chunks); predictor Lift 0.0407 / Can "
                "0.0421 repaired vs 0.0883 / 0.0661 corrupted",
    "runtime": "1.031 s per full dataset, 0.051 s per 10-demo case",
}


def _plots(res: dict[str, Any], out_dir: Path) -> list[str]:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    made = []
    grid = res.get("shift_grid")
    if grid:
        fig, ax = plt.subplots(figsize=(4.5, 4))
        names = [n for n in ("ridge_eef", "correlation", "vote", "random")]
        for i, name in enumerate(names):
            xs = [r["expected"] + (i - 1.5) * 0.08 for r in grid["rows"]]
            ys = [r[name]["shift"] for r in grid["rows"]]
            ax.scatter(xs, ys, s=14, label=name, alpha=0.8)
        lim = max(abs(r["expected"]) for r in grid["rows"]) + 1
        ax.plot([-lim, lim], [-lim, lim], "k--", lw=0.8)
        ax.set_xlabel("expected repair shift (frames)")
        ax.set_ylabel("estimated repair shift (frames)")
        ax.set_title("Estimated vs expected shift")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out_dir / "eval_estimated_vs_expected.png", dpi=120)
        plt.close(fig)
        made.append("eval_estimated_vs_expected.png")
    curves = res.get("score_curves")
    if curves:
        fig, ax = plt.subplots(figsize=(5, 3.5))
        for task, c in curves.items():
            s = [x if x is not None else float("nan") for x in c["scores"]]
            lo = min(v for v in s if v == v)
            ax.plot(c["shifts"], [v / lo for v in s], marker="o", ms=3, label=f"{task} (+4)")
        ax.axvline(-4, color="k", lw=0.8, ls="--")
        ax.set_xlabel("candidate repair shift r (frames)")
        ax.set_ylabel("held-out score / best")
        ax.set_title("Score vs shift on +4 corrupted datasets")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out_dir / "eval_score_curves.png", dpi=120)
        plt.close(fig)
        made.append("eval_score_curves.png")
    return made


def _fmt_rate(x: Any) -> str:
    return "n/a" if x is None else f"{x:.3f}"


def _subframe_rows(f: dict[str, Any], j: dict[str, Any]) -> list[tuple[str, str, str]]:
    """REPORT rows for the audit's `shift_subframe` and `shift_interval` on the fractional and
    jittered probes (absent in results written before the audit had them)."""
    out = []
    fs, js = f.get("subframe"), j.get("subframe")
    if fs:
        n = f["cases"]
        clean = ", ".join(f"{t} {v['shift_subframe']:+.2f}" for t, v in f["clean"].items()
                          if v["shift_subframe"] is not None)
        out.append(("fractional delay, `shift_subframe` (audit)",
                    f"median \\|shift_subframe + d\\| {fs['median_abs_error']} frame "
                    f"({fs['within_0.25']}/{n} within 0.25); 95 % interval covers -d in "
                    f"{fs['covers']}/{n} (median width {fs['median_interval_width']}); relative "
                    f"to the clean data's own estimate ({clean}): median "
                    f"{fs['median_relative_error']}, covered {fs['covers_relative']}/{n}"
                    + _by_sign(f), PAPER["fractional_subframe"]))
    if js:
        n = j["cases"]
        dec = ", ".join(f"{d} {k}" for d, k in js["decisions"].items())
        multi = [r for r in j["rows"] if r.get("segments", 0) > 1]
        named = "; ".join(
            f"{r['task']} {r['kind']} {r['mean']:+g} ± {r['amplitude']:g} seed {r['seed']}: "
            + ", ".join(f"episodes {a}-{b} {sh:+d}" for a, b, sh in r.get("segment_runs", []))
            for r in multi) if 0 < len(multi) <= 5 else ""
        out.append(("jittered delay, `shift_subframe` (audit)",
                    f"median \\|shift_subframe + mean\\| {js['median_abs_error']} frame "
                    f"(relative to clean {js['median_relative_error']}); interval covers -mean "
                    f"in {js['covers']}/{n} (relative {js['covers_relative']}/{n}); more "
                    f"than one segment in {j['multi_segment']}/{n}"
                    + (f" ({named})" if named else "") + f"; decisions: {dec}",
                    PAPER["jitter_subframe"]))
    return out


def _by_sign(f: dict[str, Any]) -> str:
    bs = f.get("subframe_by_sign", {})
    if len(bs) < 2:
        return ""
    return (f"; relative median {bs['positive']['median_relative_error']} for d > 0, "
            f"{bs['negative']['median_relative_error']} for d < 0")


def _subframe_shortfall(f: dict[str, Any]) -> list[str]:
    fs = f.get("subframe")
    if not fs or fs["median_abs_error"] is None:
        return []
    n = f["cases"]
    if fs["covers"] >= 0.95 * n and fs["median_abs_error"] <= f["median_abs_error"]:
        return []
    clean = ", ".join(f"{t} {v['shift_subframe']:+.2f}" for t, v in f["clean"].items()
                      if v["shift_subframe"] is not None)
    return [f"fractional-delay probe, `shift_subframe`: median absolute error "
            f"{fs['median_abs_error']} frame against {f['median_abs_error']} for the integer "
            f"estimate, 95 % interval covering -d in {fs['covers']}/{n}. The unshifted datasets' "
            f"own sub-frame estimates are {clean} (robosuite's response to a command is not "
            f"aligned to a whole frame), so relative to them the median error is "
            f"{fs['median_relative_error']} and coverage {fs['covers_relative']}/{n}"
            + _by_sign(f) + ". These are control-rate data: the sub-frame estimate is the vertex "
            "of a parabola through the integer scores, and interpolated actions are not a "
            "delayed signal, so the interval adds a fixed resolution term "
            "(`core.evidence.RESOLUTION['control']`) rather than claiming finer resolution."]


def _shortfalls(res: dict[str, Any]) -> list[str]:
    out = []
    rb = res.get("robustness", {})
    if "fractional" in rb:
        out += _subframe_shortfall(rb["fractional"])
    multi = rb.get("jitter", {}).get("multi_segment", 0)
    if multi:
        out.append(f"jittered-delay probe: the change-point search splits {multi} of "
                   f"{rb['jitter']['cases']} corpora into segments although the mean delay "
                   "never changes between episodes (the delay varies within each episode); "
                   "a corpus with segments is never `repair` as a whole (see the row above).")
    for key, label in (("sweep", "loss/regularisation sweep"),
                       ("motion_filter", "motion-filter sweep")):
        sec = rb.get(key)
        if sec and sec["exact"] < sec["cases"]:
            miss = "; ".join(", ".join(f"{k} {v}" for k, v in m.items())
                             for m in sec.get("misses", []))
            out.append(f"{label}: {sec['cases'] - sec['exact']} of {sec['cases']} cases not "
                       f"exact ({miss}).")
    cs = res.get("clean_stress", {}).get("small", {})
    for n, t in cs.items():
        big = t["tau_0.05"]["largest_repair"]
        if big > 1:
            out.append(f"clean {n}-demo subsamples: at tau 0.05 the largest kept non-zero "
                       f"estimate is {big} frames ({t['tau_0.05']['kept']} of {t['cases']} kept, "
                       f"exactness {t['tau_0.05']['exactness']}); the paper reports none above "
                       f"one frame. The decision ladder never rewrites these automatically: "
                       + ("below 20 episodes every estimate is `warn`." if int(n) < 20 else
                          "below 100 episodes a confident estimate is `inspect` at most."))
    hu = res.get("human", {}).get("tasks", {})
    weak = [f"{t} {v['exact']}/{v['cases']} ({v['episodes']} pseudo-episodes)"
            for t, v in hu.items() if v["exact"] < v["cases"]]
    if weak:
        out.append("real human demos: relative recovery not exact in " + ", ".join(weak) +
                   "; these are one demonstration each, cut into 60-step pieces, and Door's "
                   "action-state coupling is nearly flat (its audits abstain).")
    return out


def write_report(res: dict[str, Any], out_dir: Path) -> Path:
    plots = _plots(res, out_dir)
    L: list[str] = ["# Audit evidence: our figures beside the paper's", "",
                    "Generated by `actsync eval all -o benchmarks/results` from "
                    "`benchmarks/results/audit_eval.json`; do not edit by hand. Datasets: "
                    "scripted robosuite demonstrations (`actsync generate`), see the meta block "
                    "of the JSON for inputs and sizes. Section timings are in `meta.sections`.",
                    ""]
    grid = res.get("shift_grid")
    if grid:
        L += ["## Shift grid (Table II)", "",
              f"{grid['cases']} task-offset cases (offsets {grid['offsets']}; the paper's "
              f"{PAPER['grid_cases']} cases use 7 offsets per task).", "",
              "| setting | exact (ours) | within 1 (ours) | exact relative to its own unshifted"
              " estimate (ours) | exact (paper) | within 1 (paper) |",
              "|---|---|---|---|---|---|"]
        for name, v in {**grid["estimators"], **grid["subsamples"]}.items():
            p = PAPER["estimators"].get(name) or PAPER["subsamples"].get(name) or (None, None)
            L.append(f"| {name} | {_fmt_rate(v['exact'])} | {_fmt_rate(v['within1'])} | "
                     f"{_fmt_rate(v.get('relative_exact'))} | "
                     f"{_fmt_rate(p[0])} | {_fmt_rate(p[1])} |")
        L += ["", "The single-action baselines (correlation, in-sample lag, per-demo vote) are "
              "biased by one frame on our robosuite data: under the OSC_POSE controller the "
              "end effector's displacement in step t depends on a_{t-1} about as much as on a_t "
              "(the arm's momentum), so their unshifted estimate is -1 and every shifted "
              "estimate inherits that offset (within one frame in all cases, and mostly exact "
              "relative to their own unshifted answer). The default ridge adds the previous "
              "state change as a covariate and averages with the actions-only model, which "
              "removes the bias (see README, 'How the audit works')."]
        L.append("")
    cf = res.get("clean_full")
    if cf:
        L += [f"Unshifted full datasets: zero in {cf['zero']}/{cf['cases']}, decided clean in "
              f"{cf['clean_decisions']}/{cf['cases']} (paper: {PAPER['clean_full']}).", ""]
    rows: list[tuple[str, str, str]] = []
    wd = res.get("wrong_direction")
    if wd:
        rows.append(("wrong-direction repair",
                     f"expected first {wd['expected_first']}/{wd['cases']}; MSE no repair "
                     f"{wd['mean_mse_no_repair']}, opposite {wd['mean_mse_opposite']}, expected "
                     f"{wd['mean_mse_expected']}", PAPER["wrong_direction"]))
    nc = res.get("negative_controls")
    if nc:
        rows.append(("negative controls",
                     f"{nc['cases']} cases: kept {nc['kept_tau_0.05']}/{nc['cases']} at tau 0.05,"
                     f" abstain {nc['abstain_tau_0.10']}/{nc['cases']} at tau 0.10 (max "
                     f"confidence {nc['max_confidence']})", PAPER["negative_controls"]))
    cs = res.get("clean_stress")
    if cs:
        t10 = cs["tau_0.10"]
        rows.append(("clean stress (100 demos)",
                     f"{cs['cases']} cases: exact-zero {100 * cs['exact_zero']:.1f}%, largest "
                     f"repair {cs['largest_repair']}; tau 0.10 keeps {t10['kept']}/{cs['cases']},"
                     f" exactness {_fmt_rate(t10['exactness'])}", PAPER["clean_stress"]))
        sm = cs["small_all"]
        t05 = sm["tau_0.05"]
        rows.append(("clean stress (10/25/50 demos)",
                     f"{sm['cases']} cases: tau 0.05 keeps {t05['kept']}/{sm['cases']}, largest "
                     f"kept repair {t05['largest_repair']}", PAPER["clean_small"]))
    se = res.get("sessions")
    if se:
        rows.append(("pseudo-sessions",
                     f"{se['homogeneous_exact']}/{se['homogeneous']} homogeneous exact; "
                     f"{se['mixed_conflicting']}/{se['mixed']} mixed conflicting, "
                     f"{se['mixed_abstain']}/{se['mixed']} abstained", PAPER["sessions"]))
    rb = res.get("robustness")
    if rb:
        n, f, j = rb["noise"], rb["fractional"], rb["jitter"]
        rows += [("action noise <= 0.2 std", f"{n['exact']}/{n['cases']} exact", PAPER["noise"]),
                 ("fractional delay", f"{f['within1']}/{f['cases']} within 1, median "
                  f"{f['median_abs_error']}, nearest {f['nearest_integer']}/{f['cases']}",
                  PAPER["fractional"]),
                 ("jittered delay", f"{j['within1']}/{j['cases']} within 1, exact "
                  f"{j['exact']}/{j['cases']}", PAPER["jitter"]),
                 *_subframe_rows(f, j),
                 ("split seeds", f"{rb['split_seeds']['within1']}/{rb['split_seeds']['cases']} "
                  f"within 1, exactness {rb['split_seeds']['exactness']}", PAPER["split_seeds"]),
                 ("loss/regularisation sweep", f"{rb['sweep']['exact']}/{rb['sweep']['cases']} "
                  "exact", PAPER["sweep"]),
                 ("motion-filter 50-70", f"{rb['motion_filter']['exact']}/"
                  f"{rb['motion_filter']['cases']} exact", PAPER["motion_filter"])]
    ch = res.get("chunking")
    if ch:
        h8 = ch["horizons"].get("8", next(iter(ch["horizons"].values())))
        eq = all(v["repaired_equals_oracle"] for v in ch["horizons"].values())
        pred = "; ".join(f"{t} repaired {v['repaired']} / corrupted {v['corrupted']} / clean "
                         f"{v['clean']}" for t, v in ch["predictor"]["tasks"].items())
        rows.append(("action chunking", f"repaired chunks equal oracle: {eq}; horizon 8 corrupted"
                     f" MSE {h8['corrupted_mse']} ({h8['chunks']} chunks); predictor {pred}",
                     PAPER["chunking"]))
    hu = res.get("human")
    if hu:
        per = ", ".join(f"{t} {v['exact']}/{v['cases']} (clean {v['clean_shift']:+d})"
                        for t, v in hu["tasks"].items())
        rows.append(("real human demos, relative recovery", f"{hu['exact']}/{hu['cases']} exact,"
                     f" {hu['within1']}/{hu['cases']} within 1: {per}",
                     "exact in most low-data cases, within one frame in all"))
    rt = res.get("runtime")
    if rt:
        rows.append(("runtime", f"{rt['full_dataset_s']} s per full dataset, {rt['ten_demo_s']} s"
                     f" per 10-demo case; reference {rt['reference_full_dataset_s']} s",
                     PAPER["runtime"]))
    if rows:
        L += ["## Abstention, robustness, chunking, runtime", "",
              "| experiment | ours | paper |", "|---|---|---|"]
        L += [f"| {a} | {b} | {c} |" for a, b, c in rows]
        L.append("")
    short = _shortfalls(res)
    if short:
        L += ["## Where we fall short of the paper, and why", ""] + [f"- {n}" for n in short]
        L.append("")
    for p in plots:
        L += [f"![{p}](results/{p})", ""]
    path = out_dir.parent / "REPORT.md"
    with atomic_output(path) as tmp:
        tmp.write_text("\n".join(L) + "\n")
    return path
