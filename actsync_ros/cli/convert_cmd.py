"""`actsync convert`: bags, MCAP or raw robosuite demos to RoboMimic HDF5, optionally repaired."""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from .common import (add_audit_options, add_input_options, add_overwrite_option,
                     baseline_refusal, check_paths, command_settings, info, load_inputs,
                     refusal)

__all__ = ["register", "run"]

EXIT_REFUSED = 3
#: Episode.states keys that hold a flattened simulator state (written as ``states``)
_SIM_STATE_KEYS = ("sim_state", "states")


def _demos(corpus: Any) -> list[Any]:
    """The corpus as demos; a simulator-state feature becomes the demo's ``states``."""
    from ..io import demos_from_corpus
    from ..io.robomimic import DemoRecord

    out = []
    for d in demos_from_corpus(corpus):
        sim = next((k for k in _SIM_STATE_KEYS if k in d.obs and k not in corpus.state_keys),
                   None)
        if sim is None:
            out.append(d)
            continue
        obs = {k: v for k, v in d.obs.items() if k != sim}
        nxt = {k: v for k, v in d.next_obs.items() if k != sim}
        out.append(DemoRecord(obs, nxt, d.actions, d.rewards, d.dones, states=d.obs[sim],
                              attrs=d.attrs))
    return out


def _env_args(corpus: Any) -> dict[str, Any]:
    env = corpus.meta.get("env_args") if corpus.meta else None
    if isinstance(env, dict):
        return dict(env)
    kwargs = {} if corpus.period_s is None else {"control_freq": round(1.0 / corpus.period_s, 6)}
    return {"env_name": "unknown", "type": 1, "env_kwargs": kwargs}


def run(args: argparse.Namespace) -> int:
    from ..core import audit
    from ..core.repair import repair
    from ..io import write_demos

    out = Path(args.output)
    check_paths(args, args.inputs, writes=[out])
    settings = command_settings(args, audit=bool(args.repair))
    cfg = settings.audit
    if cfg is not None:
        refused = baseline_refusal("convert", cfg)
        if refused is not None:
            info(refused)
            return EXIT_REFUSED
    corpus = load_inputs(settings, args.inputs)
    if corpus.n_episodes == 0:  # read fine, nothing usable: no demos to write
        from ..io import ReaderError

        raise ReaderError("nothing to convert: " + "; ".join(
            map(str, corpus.meta.get("unusable") or ["no episodes"])))
    prov: dict[str, Any] = {"operation": "convert", "inputs": [str(i) for i in args.inputs],
                            "repaired": bool(args.repair)}
    if args.repair:
        report = audit(corpus, config=cfg)
        if report.decision != "repair":
            info(refusal("convert", report))
            return EXIT_REFUSED
        corpus = repair(corpus, report.repair_shift)  # relative to a declared expected shift
        prov.update(shift=report.repair_shift,
                    shift_s=(None if report.period_s is None
                             else round(report.repair_shift * report.period_s, 9)),
                    confidence=report.confidence, decision=report.decision)
    prov["bags"] = corpus.meta.get("bags") if corpus.meta else None
    demos = _demos(corpus)
    write_demos(out, demos, _env_args(corpus), prov)
    steps = sum(int(d.actions.shape[0]) for d in demos)
    what = (f", repair shift {prov['shift']:+d} ({prov['shift_s']} s)" if args.repair else "")
    print(f"actsync convert: wrote {out} ({len(demos)} demos, {steps} steps{what})")
    return 0


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "convert", help="convert bags/MCAP/raw robosuite demos to RoboMimic HDF5",
        description="Convert ROS 2 bags (sqlite3/MCAP), .mcap files, ROS 1 .bag files or raw "
                    "robosuite demos to one RoboMimic HDF5. With --repair, audit first and "
                    "write a repaired file only when the decision is repair (else exit 3).")
    p.add_argument("inputs", nargs="+", metavar="INPUT")
    p.add_argument("-o", "--output", required=True, metavar="OUTPUT.hdf5")
    p.add_argument("--repair", action="store_true",
                   help="audit and write the repaired corpus only when the decision is repair")
    add_overwrite_option(p)
    add_audit_options(p)
    add_input_options(p)
    p.set_defaults(func=run)
