"""Tables and plots of ``actsync.bc/1`` results: CSV, markdown and a bar plot with the
per-seed points. Everything is computed from the per-seed success counts alone, so the files
next to ``bc_validation.json`` can always be regenerated from it. Label-shift runs (no
``"kind"``) fill the main table; runs of the other kinds (``gripper_lag``, ``fractional``,
``drift``) fill a second one that sets their finer repair against the whole-corpus one."""
from __future__ import annotations

import csv
import io
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .schema import run_conditions as _conditions
from .stats import PairedInterval, Tally, tally

__all__ = ["run_tally", "markdown", "write_table_files", "plot_runs", "CONDITIONS"]

CONDITIONS = ("clean", "corrupt", "actsync", "oracle")
LABELS = {"clean": "clean-trim", "corrupt": "corrupted", "actsync": "ActSync-repaired",
          "oracle": "oracle-repaired", "per_channel": "per-channel", "subframe": "sub-frame",
          "per_segment": "per-segment"}
COLORS = {"clean": "#4c72b0", "corrupt": "#c44e52", "actsync": "#55a868", "oracle": "#8172b2",
          "per_channel": "#dd8452", "subframe": "#dd8452", "per_segment": "#dd8452"}


def _finer(run: Mapping[str, Any]) -> str | None:
    extra = [c for c in _conditions(run) if c not in CONDITIONS]
    return extra[0] if extra else None


def run_tally(run: Mapping[str, Any]) -> Tally | None:
    """The statistics of a results-file run over its seeds with all cells (``stats.tally``,
    as ``validation.json`` has them); None when no seed is complete."""
    conds = _conditions(run)
    rows = [r for r in run["seeds"] if all(r.get(c) is not None for c in conds)]
    return tally(rows, conds, int(run["rollouts_per_seed"]), _finer(run))


def _pct(x: float) -> str:
    return f"{100 * x:.1f}%"


def _fmt(x: float | None, nd: int = 3) -> str:
    return "n/a" if x is None else f"{x:.{nd}f}"


def _delta(ci: PairedInterval) -> str:
    lo, hi = ci.low, ci.high
    band = "" if lo is None or hi is None else f" [{100 * lo:+.1f}, {100 * hi:+.1f}]"
    return f"{100 * ci.mean:+.1f} pp{band}"


def markdown(doc: Mapping[str, Any]) -> str:
    """A summary table (one row per run) and a per-seed table for each run."""
    lines = ["| task | shift | seeds x rollouts | clean-trim | corrupted | ActSync (r, decision) "
             "| oracle | damage: clean - corrupted [95% CI], sign p | recovery "
             "| ActSync > corrupted | ActSync - corrupted [95% CI], sign p | clean gate |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    per_seed = []
    kinds = ["", "Other timing faults: the finer repair against the whole-corpus one "
             "(ActSync).", "",
             "| task | kind | K | seeds x rollouts | clean-trim | corrupted "
             "| ActSync (r, decision) | finer repair | oracle | damage [95% CI] "
             "| finer - ActSync [95% CI], sign p "
             "| finer > ActSync | finer recovery |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    n_kinds = 0
    for run in doc["runs"]:
        s = run_tally(run)
        conds = _conditions(run)
        if s is not None:
            tot, rate, m = s.totals, s.rates, s.seeds * s.rollouts
            cell = {c: f"{tot[c]}/{m} ({_pct(rate[c])})" for c in conds}
            act = (f"{cell['actsync']} (r={int(run['actsync_shift']):+d}, "
                   f"{run['actsync_decision']})")
            dmg = s.pairs[("clean", "corrupt")]
            won = s.pairs[("actsync", "corrupt")]
        if s is not None and s.finer is not None:
            n_kinds += 1
            f = s.finer
            fin = s.pairs[(f, "actsync")]
            kinds.append(
                f"| {run['task']} | {run.get('kind')} | {float(run['shift']):+g} "
                f"| {s.seeds} x {s.rollouts} | {cell['clean']} | {cell['corrupt']} "
                f"| {act} | {f}: {cell[f]} | {cell['oracle']} | {_delta(dmg.interval)} "
                f"| {_delta(fin.interval)}, p={fin.sign.p_value:.4f} "
                f"| {fin.sign.n_pos}/{s.seeds} seeds (worse in {fin.sign.n_neg}) "
                f"| {_fmt(s.recovery_of(f))} |")
        elif s is not None:
            lines.append(
                f"| {run['task']} | {int(run['shift']):+d} | {s.seeds} x {s.rollouts} "
                f"| {cell['clean']} | {cell['corrupt']} | {act} "
                f"| {cell['oracle']} | {_delta(dmg.interval)}, "
                f"p={dmg.sign.p_value:.4f} | {_fmt(s.recovery_of('actsync'))} "
                f"| {won.sign.n_pos}/{s.seeds} seeds "
                f"| {_delta(won.interval)}, p={won.sign.p_value:.4f} | {s.gate} |")
        if not any(r.get(c) is not None for r in run["seeds"] for c in conds):
            continue
        what = "" if "kind" not in run else f" ({run['kind']})"
        per_seed.append(f"\n{run['task']}, shift {float(run['shift']):+g}{what}, successes "
                        f"out of {int(run['rollouts_per_seed'])} rollouts per seed:\n")
        per_seed.append("| seed | " + " | ".join(LABELS[c] for c in conds) + " |")
        per_seed.append("|---|" + "---|" * len(conds))
        for r in run["seeds"]:
            vals = ["-" if r.get(c) is None else str(r[c]) for c in conds]
            per_seed.append(f"| {r['seed']} | " + " | ".join(vals) + " |")
    if n_kinds and len(lines) == 2:  # no label-shift run: no empty main table
        lines, kinds = [], kinds[1:]
    return "\n".join(lines + (kinds if n_kinds else []) + per_seed) + "\n"


def _csv(doc: Mapping[str, Any]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["task", "shift", "horizon", "rollouts", "seed", "condition", "successes",
                "success_rate", "actsync_shift", "actsync_decision", "kind"])
    for run in doc["runs"]:
        n = int(run["rollouts_per_seed"])
        for r in run["seeds"]:
            for c in _conditions(run):
                if r.get(c) is None:
                    continue
                w.writerow([run["task"], run["shift"], run["horizon"], n, r["seed"], c, r[c],
                            f"{int(r[c]) / n:.4f}", run["actsync_shift"],
                            run["actsync_decision"], run.get("kind", "label_shift")])
    return buf.getvalue()


#: panels per row of the validation plot
PLOT_COLUMNS = 4


def plot_runs(doc: Mapping[str, Any], path: Path) -> None:
    """Success rate per condition (bars: mean over seeds) with each seed as a point."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    runs = [(r, s) for r in doc["runs"] if (s := run_tally(r)) is not None]
    if not runs:
        return
    cols = min(len(runs), PLOT_COLUMNS)
    rows_n = -(-len(runs) // cols)
    fig, axes = plt.subplots(rows_n, cols, figsize=(3.6 * cols + 0.6, 3.4 * rows_n),
                             squeeze=False, sharey=True)
    for ax in axes.flat[len(runs):]:
        ax.set_visible(False)
    rng = np.random.default_rng(0)
    for ax, (run, s) in zip(axes.flat, runs):
        n = s.rollouts
        conds = _conditions(run)
        rows = [r for r in run["seeds"] if all(r.get(c) is not None for c in conds)]
        for i, c in enumerate(conds):
            ax.bar(i, s.rates[c], color=COLORS[c], alpha=0.55, width=0.7)
            pts = np.array([int(r[c]) / n for r in rows])
            ax.scatter(i + rng.uniform(-0.18, 0.18, pts.size), pts, color=COLORS[c],
                       edgecolor="black", linewidth=0.5, s=18, zorder=3)
        act = "ActSync\n(abstained)" if run["actsync_decision"] == "abstain" else \
            f"ActSync\n(r={int(run['actsync_shift']):+d})"
        ticks = {"clean": "clean", "corrupt": f"{float(run['shift']):+g}", "actsync": act,
                 "oracle": "oracle", "per_channel": "per\nchannel", "subframe": "sub-\nframe",
                 "per_segment": "per\nsegment"}
        ax.set_xticks(range(len(conds)), [ticks[c] for c in conds])
        rec = s.recovery_of("actsync")
        what = str(run.get("kind", "label shift")).replace("_", " ")
        ax.set_title(f"{run['task']}, {what} {float(run['shift']):+g}\n"
                     f"{s.seeds} seeds x {n} rollouts, recovery {_fmt(rec, 2)}", fontsize=9)
        ax.set_ylim(0, 1.05)
        ax.grid(axis="y", alpha=0.3)
    for row in axes:
        row[0].set_ylabel("success rate")
    fig.tight_layout()
    from ..io.atomic import atomic_output

    with atomic_output(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)


def write_table_files(doc: Mapping[str, Any], stem: Path, plot: bool = True) -> list[Path]:
    """Write ``stem``.csv, .md and (when any seed is complete) .png atomically."""
    from ..io.atomic import atomic_output

    stem = Path(stem)
    written: list[Path] = []
    for suffix, text in ((".csv", _csv(doc)), (".md", markdown(doc))):
        p = stem.with_name(stem.name + suffix)
        with atomic_output(p) as tmp:
            tmp.write_text(text)
        written.append(p)
    if plot:
        p = stem.with_name(stem.name + ".png")
        plot_runs(doc, p)
        if p.exists():
            written.append(p)
    return written

