"""The live monitor's levels at the defaults, rehearsed offline (`actsync monitor-replay`'s
session logic) on long streams: aligned, a constant 2-frame lead, a change 0 -> 3 frames half
way, and a state topic the commands do not drive (each episode's state from another episode).

    PYTHONPATH=. python benchmarks/monitor_levels.py --minutes 120 \\
        --input Lift=lift.hdf5 --input Can=can.hdf5 --input Square=square.hdf5 \\
        --input sample=actsync_ros/data/lift_sample.hdf5

writes benchmarks/results/monitor_levels.json: per input and case the `summarize` summary and
the acceptance figures (share of audits after a 60 s warm-up that are right, level changes per
hour, time to the first correct WARN, to ERROR after the change).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from actsync_ros import load  # noqa: E402
from actsync_ros.eval.monitor_replay import (  # noqa: E402
    WARM_UP_S, corpus_episodes, monitor_params, rehearse, summarize)

CASES = ("aligned", "lead2", "change0to3", "foreign_state")


def _foreign(episodes: list, seed: int) -> list:
    """Each episode's commands with another episode's state (cut or held to its length)."""
    perm = np.roll(np.arange(len(episodes)), 1 + seed % max(1, len(episodes) - 1))
    out = []
    for (_, act), j in zip(episodes, perm):
        st = episodes[j][0]
        idx = np.minimum(np.arange(len(act)), len(st) - 1)
        out.append((st[idx], act))
    return out


def _share(audits: list, ok: Any, since: float) -> float | None:
    late = [a for a in audits if a["t"] > since]
    return round(sum(bool(ok(a)) for a in late) / len(late), 4) if late else None


def run_case(name: str, path: str, case: str, minutes: float) -> dict[str, Any]:
    corpus = load(path, progress=False)
    period = corpus.period_s or 0.05
    eps = corpus_episodes(corpus)
    params = monitor_params(**{"arm.control_period_s": period})
    kw: dict[str, Any] = {"minutes": minutes}
    if case == "lead2":
        kw["lead"] = 2
    elif case == "change0to3":
        kw.update(change_at=minutes * 30.0, change_to=3)
    elif case == "foreign_state":
        eps = _foreign(eps, 0)
    t0 = time.perf_counter()
    rows, switch = rehearse(eps, period, params, **kw)
    took = time.perf_counter() - t0
    doc = summarize(rows, lead=kw.get("lead", 0), switch=switch, change_to=kw.get("change_to"))
    a, s = doc["audits"], doc["summary"]
    out: dict[str, Any] = {"input": name, "case": case, "replay_s": round(took, 1),
                           "summary": s}
    if case == "aligned":
        out["ok_share_after_warm_up"] = _share(a, lambda x: x["level"] == "OK", WARM_UP_S)
    elif case == "lead2":
        out["right_share_after_warm_up"] = _share(
            a, lambda x: x["level"] == "WARN" and x["shift_frames"] == -2, WARM_UP_S)
    elif case == "change0to3" and switch is not None:
        err = s["error_after_change_s"]
        out["ok_share_before_change"] = round(
            sum(x["level"] == "OK" for x in a if WARM_UP_S < x["t"] < switch)
            / max(1, sum(WARM_UP_S < x["t"] < switch for x in a)), 4)
        if err is not None:
            end = next((x["t"] for x in a if x["t"] > switch + err and x["level"] != "ERROR"),
                       None)
            out["error_ends_s_after_change"] = None if end is None else round(end - switch, 1)
            out["shift_minus3_share_after_error"] = None if end is None else _share(
                a, lambda x: x["shift_frames"] == -3, end - 1e-9)
    else:
        out["weak_coupling_warn_share_after_warm_up"] = _share(
            a, lambda x: x["level"] == "WARN" and "coupling" in x["message"], WARM_UP_S)
    return out


def merge(paths: list[Path], out: Path, command: str = "") -> int:
    """Earlier runs in one document: each case from the last file that has it."""
    docs = [json.loads(p.read_text()) for p in paths]
    by_case: dict[tuple[str, str], dict[str, Any]] = {}
    for i, doc in enumerate(docs):
        for r in doc["results"]:
            by_case[(r["input"], r["case"])] = dict(r, made_by=i)
    names = list(dict.fromkeys(r["input"] for d in docs for r in d["results"]))
    results = [by_case[(n, c)] for n in names for c in CASES if (n, c) in by_case]
    doc = {"commands": [d.get("command") for d in docs], "merged_by": command,
           "minutes": docs[-1]["minutes"],
           "results": results, "pending": []}
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n")
    tmp.replace(out)
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--input", action="append", metavar="NAME=PATH")
    ap.add_argument("--merge", nargs="+", metavar="JSON",
                    help="no replay: combine earlier outputs (a later file's case replaces an "
                         "earlier one's) into --output, with the commands that made each")
    ap.add_argument("--minutes", type=float, default=120.0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("-o", "--output", default="benchmarks/results/monitor_levels.json")
    args = ap.parse_args(argv)
    if args.merge:
        return merge([Path(p) for p in args.merge], Path(args.output),
                     "PYTHONPATH=. python benchmarks/monitor_levels.py "
                     + " ".join(sys.argv[1:] if argv is None else argv))
    if not args.input:
        ap.error("--input NAME=PATH is needed (or --merge)")
    inputs = [tuple(s.split("=", 1)) for s in args.input]
    cases = args.cases.split(",")
    todo = [(n, p, c, args.minutes) for n, p in inputs for c in cases]
    command = ("PYTHONPATH=. python benchmarks/monitor_levels.py "
               + " ".join(sys.argv[1:] if argv is None else argv))
    done: dict[tuple[str, str], dict[str, Any]] = {}

    def write() -> None:
        """The results so far, in input and case order (rewritten as each case ends, so a
        run cut short keeps what it finished; ``pending`` lists the rest)."""
        results = [done[(n, c)] for n, _, c, _ in todo if (n, c) in done]
        pending = [f"{n}/{c}" for n, _, c, _ in todo if (n, c) not in done]
        doc = {"command": command, "minutes": args.minutes, "results": results,
               "pending": pending}
        out = Path(args.output)
        tmp = out.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(doc, indent=2) + "\n")
        tmp.replace(out)

    # the cases the rules are least sure of first
    order = sorted(todo, key=lambda t: (CASES[::-1].index(t[2]) if t[2] in CASES else 0))
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(run_case, *t) for t in order]
        for fut in as_completed(futures):
            r = fut.result()
            done[(r["input"], r["case"])] = r
            write()
            figs = {k: v for k, v in r.items() if k not in ("summary", "input", "case")}
            s = r["summary"]
            print(f"{r['input']:>8} {r['case']:<14} changes/h "
                  f"{s['level_changes_per_hour']:6.2f} first WARN {s['first_correct_warn_s']} "
                  f"ERROR after {s['error_after_change_s']} {figs}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
