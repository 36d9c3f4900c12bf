"""The real-data atlas: every real dataset in ``../shared/data/`` audited at the defaults.

For each dataset: the default audit (decision, shift, sub-frame shift and its interval,
confidence, action model, channels, reasons, echoes, input warnings); relative recovery on
injected label shifts k = +-1..+-5 (a_t <- a_{t+k}; exact when the estimate moves by exactly
-k from the unshifted one, 10 cases); and a circular-shift negative control (each episode's
actions rotated by a random amount, seeded: every action kept, its timing broken), which must
abstain. Datasets found:

- ``robosuite-human-demos/*.hdf5``: raw robosuite demos (one human demo per file, end-effector
  positions by forward kinematics, 60-step pseudo-episodes; needs robosuite);
- every LeRobot directory (``meta/info.json``): the G1 humanoid (v2.1), Reachy2 (v3.0).

    python benchmarks/real_atlas.py --out benchmarks/results/real_atlas.json [--md PATH]

Progress goes to stderr; the Markdown table (the README's) to stdout, or to ``--md``.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
SHIFTS = (-5, -4, -3, -2, -1, 1, 2, 3, 4, 5)
SCHEMA = "actsync.real_atlas/1"


def datasets(data: Path) -> list[tuple[str, Path]]:
    """(name, path) of every real dataset under ``data``, in a stable order."""
    out = []
    for d in sorted(p for p in data.iterdir() if p.is_dir()):
        if (d / "meta" / "info.json").is_file():
            out.append((d.name, d))
        else:
            out.extend((f"{d.name}/{f.stem}", f) for f in sorted(d.glob("*.hdf5")))
    return out


def _channels(rep: dict[str, Any]) -> list[dict[str, Any]]:
    return [{k: c.get(k) for k in ("name", "action_dims", "shift", "shift_subframe",
                                   "confidence", "coupling", "decision", "reasons")}
            for c in rep.get("channels", [])]


def _summary(rep: dict[str, Any]) -> dict[str, Any]:
    keys = ("n_episodes", "n_samples", "period_s", "max_shift", "decision", "shift", "shift_s",
            "shift_subframe", "shift_interval", "confidence", "confidence_paper", "coupling",
            "action_model", "action_model_reason", "reasons", "search", "echo")
    out = {k: rep[k] for k in keys if k in rep}
    out["channels"] = _channels(rep)
    out["warnings"] = list(rep.get("input_meta", {}).get("warnings", []))
    return out


def lagged_correlation(pairs: list[tuple[Any, Any]], width: int, lags: range
                       ) -> tuple[int, float]:
    """The lag L (frames) at which the state's change over ``width`` frames correlates best
    with the target's change L frames before it, and that correlation (pooled over
    episodes and dimensions). A plain cross-correlation, independent of the audit."""
    best = (0, -np.inf)
    for lag in lags:
        num = da2 = ds2 = 0.0
        for s, a in pairs:
            ds, da = s[width:] - s[:-width], a[width:] - a[:-width]
            x, y = (da[:len(da) - lag], ds[lag:]) if lag >= 0 else (da[-lag:], ds[:lag])
            num += float((x * y).sum())
            da2 += float((x * x).sum())
            ds2 += float((y * y).sum())
        r = num / np.sqrt(da2 * ds2) if da2 > 0 and ds2 > 0 else -np.inf
        if r > best[1]:
            best = (lag, r)
    return best[0], round(float(best[1]), 3)


def state_evidence(corpus: Any, channel: dict[str, Any] | None,
                   target: bool = False) -> dict[str, Any]:
    """How the state of a channel (or the whole corpus) moves: the share of steps whose state
    changes at all, against the share whose command changes (mean over dimensions), and the
    state's smallest step between distinct values (median over dimensions: a quantised
    sensor shows a coarse one). For absolute targets, also the lag of the best plain
    cross-correlation of target and state changes, frame to frame and over 5 frames."""
    keys = tuple(channel.get("state_keys") or corpus.state_keys) if channel else \
        tuple(corpus.state_keys)
    s_dims = channel.get("state_dims") if channel and len(keys) == 1 else None
    a_dims = channel.get("action_dims") if channel else None
    pairs = [(e.state_matrix(keys)[:e.n_steps][:, s_dims or slice(None)],
              np.asarray(e.actions)[:, a_dims or slice(None)]) for e in corpus.episodes]
    S = np.concatenate([s for s, _ in pairs])
    A = np.concatenate([a for _, a in pairs])
    quanta = []
    for j in range(S.shape[1]):
        u = np.unique(S[:, j])
        if len(u) > 1:
            quanta.append(float(np.diff(u).min()))
    return {"state_change_share": round(float((np.diff(S, axis=0) != 0).mean()), 3),
            "command_change_share": round(float((np.diff(A, axis=0) != 0).mean()), 3),
            "distinct_state_values": int(np.median([len(np.unique(S[:, j]))
                                                    for j in range(S.shape[1])])),
            "state_quantum": None if not quanta else float(f"{np.median(quanta):.3g}"),
            **({} if not target or S.shape[1] != A.shape[1] else {
                "xcorr_lag_1f": lagged_correlation(pairs, 1, range(-20, 21)),
                "xcorr_lag_5f": lagged_correlation(pairs, 5, range(-20, 21))})}


def atlas_one(name: str, path: Path, seed: int, say: Any) -> dict[str, Any]:
    from actsync_ros import audit, load
    from actsync_ros.core.perturb import circular_shift
    from actsync_ros.core.repair import label_shift

    t0 = time.monotonic()
    corpus = load(path)
    base = audit(corpus, seed=seed).to_dict()
    say(f"{name}: {corpus.n_episodes} episodes; default {base['decision']} shift "
        f"{base['shift']:+d} confidence {base['confidence']:.3f} "
        f"({time.monotonic() - t0:.0f} s)")
    target = base["action_model"] == "target"
    evidence = {c["name"]: state_evidence(corpus, c, target)
                for c in base.get("channels", [])} or {"all": state_evidence(corpus, None,
                                                                              target)}
    rows = []
    for k in SHIFTS:
        rk = audit(label_shift(corpus, k), seed=seed).to_dict()
        rows.append({"label_shift": k, "shift": rk["shift"], "confidence": rk["confidence"],
                     "decision": rk["decision"], "exact": rk["shift"] - base["shift"] == -k,
                     "channels": {c["name"]: c["shift"] for c in rk.get("channels", [])}})
        say(f"{name}: label shift {k:+d} -> {rk['shift']:+d} "
            f"({'exact' if rows[-1]['exact'] else 'off'}; {time.monotonic() - t0:.0f} s)")
    neg = audit(circular_shift(corpus, np.random.default_rng(seed)), seed=seed).to_dict()
    say(f"{name}: circular-shift control {neg['decision']} ({time.monotonic() - t0:.0f} s)")
    return {"name": name, "path": str(path.relative_to(path.parents[1]))
            if "robosuite" in name else path.name,
            "default": _summary(base),
            "state_evidence": evidence,
            "relative": {"cases": len(rows), "exact": sum(r["exact"] for r in rows),
                         "rows": rows},
            "negative_control": {"kind": "circular shift", "decision": neg["decision"],
                                 "shift": neg["shift"], "confidence": neg["confidence"],
                                 "reasons": neg["reasons"], "abstains":
                                     neg["decision"] == "abstain"},
            "seconds": round(time.monotonic() - t0, 1)}


def _fmt(x: float | None, nd: int = 2, sign: bool = True) -> str:
    if x is None:
        return "n/a"
    return f"{x:+.{nd}f}" if sign else f"{x:.{nd}f}"


def _head(reason: str) -> str:
    """A reason's first clause (up to its first colon or semicolon)."""
    return reason.split(";")[0].split(": ")[0]


def verdict(d: dict[str, Any]) -> str:
    """What the tool gets right at defaults, or where it is not right, with the reason."""
    dflt, rel, neg = d["default"], d["relative"], d["negative_control"]
    notes = []
    if dflt["decision"] in ("abstain", "warn") and dflt["reasons"]:
        notes.append(f"{dflt['decision']}: {_head(dflt['reasons'][0])}")
    if rel["exact"] < rel["cases"]:
        off = [r["label_shift"] for r in rel["rows"] if not r["exact"]]
        notes.append(f"not right at defaults: injected shifts {', '.join(f'{k:+d}' for k in off)}"
                     f" not recovered exactly")
    if not neg["abstains"]:
        notes.append(f"not right at defaults: the circular-shift control gave "
                     f"{neg['decision']} {neg['shift']:+d} (must abstain)")
    for c in dflt["channels"][1:]:
        if c["decision"] == "abstain" and c["reasons"]:
            notes.append(f"{c['name']} abstain: {_head(c['reasons'][0])}")
    if dflt.get("echo"):
        notes.append("echo: " + ", ".join(f"state dims {e['state_dims']} lag {e['lag']}"
                                          for e in dflt["echo"]))
    for w in dflt["warnings"]:
        notes.append("warning: " + w.split(": ", 1)[-1].split(": read")[0])
    return "; ".join(notes) or "right at defaults"


def markdown(rows: list[dict[str, Any]]) -> str:
    head = ("| dataset | episodes | decision | shift | sub-frame | 95% interval | confidence "
            "| model | channels | relative exact | circular control | notes |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for d in rows:
        f = d["default"]
        iv = f.get("shift_interval")
        neg = d["negative_control"]["decision"]
        chans = ", ".join(f"{c['name']} {c['shift']:+d} ({c['confidence']:.3f}, "
                          f"{c['decision']})" for c in f["channels"]) or "one"
        lines.append(
            f"| {d['name']} | {f['n_episodes']} | {f['decision']} | {f['shift']:+d} | "
            f"{_fmt(f.get('shift_subframe'))} | "
            f"{'n/a' if not iv else f'{iv[0]:+.2f}..{iv[1]:+.2f}'} | "
            f"{f['confidence']:.3f} | {f['action_model']} | {chans} | "
            f"{d['relative']['exact']}/{d['relative']['cases']} | "
            f"{neg} | {verdict(d)} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" /
                    "real_atlas.json")
    ap.add_argument("--md", type=Path, default=None, help="write the Markdown table here")
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", default=None, help="substring of the dataset names to run")
    args = ap.parse_args(argv)
    found = [(n, p) for n, p in datasets(args.data) if args.only is None or args.only in n]
    if not found:
        print(f"real_atlas: no dataset under {args.data}", file=sys.stderr)
        return 2
    t0 = time.monotonic()

    def say(msg: str) -> None:
        print(f"[{time.monotonic() - t0:6.0f} s] {msg}", file=sys.stderr, flush=True)

    rows = []
    for i, (name, path) in enumerate(found, 1):
        say(f"dataset {i}/{len(found)}: {name}")
        rows.append(atlas_one(name, path, args.seed, say))
    from actsync_ros.cli.common import write_json

    out = {"schema": SCHEMA, "command": "python benchmarks/real_atlas.py --out "
           f"{args.out.as_posix()}", "seed": args.seed, "label_shifts": list(SHIFTS),
           "datasets": rows}
    for d in rows:
        d["verdict"] = verdict(d)
    write_json(out, str(args.out))  # atomic: a stopped run leaves the old file
    table = markdown(rows)
    if args.md is not None:
        args.md.write_text(table)
    else:
        sys.stdout.write(table)
    say(f"wrote {args.out} ({len(rows)} datasets)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
