"""`actsync audit`, `repair`, `corrupt`."""
from __future__ import annotations

import argparse
import contextlib
from pathlib import Path

from ..core.report import with_engine
from .common import (add_audit_options, add_engine_options, add_input_options,
                     add_overwrite_option, baseline_refusal, check_paths, command_settings,
                     engine_options, info, load_inputs, reader_settings, refusal,
                     stream_plan, write_json)
from .gate import add_gate_options, finish, gate_options

__all__ = ["register"]

EXIT_REFUSED = 3


def cmd_audit(args: argparse.Namespace) -> int:
    gate = gate_options(args)
    summary = None if gate.append else gate.summary  # the step summary is appended to
    check_paths(args, args.inputs, writes=[args.json, args.html, summary])
    settings = command_settings(args)
    cfg = settings.audit_config()
    opts = engine_options(args)
    stream = stream_plan(args, opts, settings)
    if stream is not None:  # one input larger than memory: part by part (docs/scale.md)
        from ..engine.stream import audit_stream

        report, engine, episodes = audit_stream(stream, cfg, opts.workers,
                                                per_episode=args.per_episode,
                                                inputs=args.inputs)
    elif (opts.engine, opts.workers, opts.cache_dir, opts.skip_bad) == ("local", 1, None, False):
        from ..core import audit
        from ..engine import engine_summary

        corpus = load_inputs(settings, args.inputs)   # one process: the corpus in memory
        report = audit(corpus, config=cfg)
        engine = engine_summary()
        episodes = [{"id": e.episode_id, "session": e.session, "n_steps": e.n_steps}
                    for e in corpus.episodes] if args.per_episode else None
    else:
        from ..api import readers
        from ..engine import audit_inputs

        reader, smap = reader_settings(settings)
        report, engine, episodes = audit_inputs(args.inputs, cfg, opts, reader, smap,
                                                per_episode=args.per_episode, readers=readers())
    report = with_engine(report, engine, episodes)
    if args.html is not None:
        from ..eval.html_report import write_html

        write_html(report.to_dict(), Path(args.html))
    if args.json is not None:
        write_json(report.to_dict(), args.json)
    if args.json != "-" and gate.summary != "-":
        print("actsync audit: " + ", ".join(args.inputs))
        print(report.summary())
    return finish(gate, report)


def cmd_repair(args: argparse.Namespace) -> int:
    from ..core import audit
    from ..core.errors import CoreError
    from ..io import WriterError

    from ..io.hf_cache import resolve_input

    args.input = resolve_input(args.input)  # hf://datasets/ORG/NAME: the local copy
    src, dst = Path(args.input), Path(args.output)
    check_paths(args, [args.input], **_outputs(src, args.output))
    by_parts = args.per_segment or args.per_session or args.per_channel or args.subframe
    if by_parts:
        return _repair_parts(args, src, dst)
    forced = args.shift != "auto" and args.force
    if args.force and args.shift == "auto":
        raise WriterError("--force needs an explicit --shift N (the audit's estimate is only "
                          "written automatically when its decision is repair)")
    wanted = None if args.shift == "auto" else _int_shift(args.shift)
    settings = command_settings(args)
    cfg = settings.audit_config()
    if not forced:
        refused = baseline_refusal("repair", cfg)
        if refused is not None:
            info(refused)
            return EXIT_REFUSED
    corpus = load_inputs(settings, [args.input])
    report, audit_error = None, None
    try:
        report = audit(corpus, config=cfg)
    except CoreError as err:
        if not forced:
            raise
        audit_error = str(err)  # a forced write of a reviewed shift needs no audit
    if not forced and report is not None:
        if report.decision != "repair":
            info(refusal("repair", report))
            return EXIT_REFUSED
        if wanted is not None and wanted != report.repair_shift:
            info(f"actsync repair: refused, nothing written: the audit estimates "
                 f"{report.repair_shift:+d}, not {wanted:+d}; add --force to write {wanted:+d} "
                 f"anyway")
            return EXIT_REFUSED
    shift = report.repair_shift if wanted is None and report is not None else int(wanted or 0)
    prov = {"operation": "repair", "shift": shift, "forced": forced,
            "confidence": None if report is None else report.confidence,
            "decision": None if report is None else report.decision,
            "audit_shift": None if report is None else report.shift,
            "estimator": cfg.estimator}
    if audit_error is not None:
        prov["audit_error"] = audit_error
    _write_relabelled(src, dst, shift, prov, args)
    seen = ("audit failed" if report is None else
            f"audit: {report.decision}, shift {report.shift:+d}, "
            f"confidence {report.confidence:.3f}")
    print(f"actsync repair: wrote {dst} (repair shift {shift:+d}"
          + (f", forced; {seen})" if forced else f", confidence {prov['confidence']:.3f})"))
    return 0


def _repair_parts(args: argparse.Namespace, src: Path, dst: Path) -> int:
    """``repair --per-segment | --per-session | --per-channel | --subframe``: every part by
    its own shift, where its own verdict allows it (or with --force)."""
    from ..core import audit
    from ..core.errors import ConfigError
    from ..core.parts import plan_parts
    from ..io import write_relabelled
    from ..io.lerobot import is_lerobot

    if args.per_segment and args.per_session:
        raise ConfigError("--per-segment and --per-session exclude each other: the segments "
                          "are found over all sessions; choose one")
    if args.shift != "auto":
        raise ConfigError("--shift N repairs the whole input by one shift; leave it out with "
                          "--per-segment, --per-session, --per-channel or --subframe")
    if is_lerobot(src):
        raise ConfigError(f"{src}: a repair by parts writes RoboMimic HDF5; for a LeRobot "
                          f"dataset repair one reviewed shift with --shift N --force")
    settings = command_settings(args)
    cfg = settings.audit_config()
    corpus = load_inputs(settings, [args.input])
    report = audit(corpus, config=cfg)
    by = "segment" if args.per_segment else "session" if args.per_session else None
    plan = plan_parts(corpus, report, cfg, by=by, per_channel=args.per_channel,
                      force=args.force, subframe=args.subframe)
    what = ", ".join(f"{p['part']}: {p['shift']:+d}" + ("" if p["repaired"] else " kept")
                     for p in plan.parts)
    if not plan.repaired:
        info(f"actsync repair: refused, nothing written: no part needs and allows a repair "
             f"({'; '.join(p['part'] + ': ' + p['why'] for p in plan.parts)})")
        return EXIT_REFUSED
    prov = {"operation": "repair", "by": by or "corpus", "per_channel": args.per_channel,
            "subframe": args.subframe, "forced": args.force, "decision": report.decision,
            "audit_shift": report.shift, "confidence": report.confidence,
            "estimator": cfg.estimator, "parts": plan.parts}
    write_relabelled(src, dst, plan.offsets, prov)
    print(f"actsync repair: wrote {dst} by parts ({what})")
    for p in plan.parts:
        print(f"  {p['part']} (episodes {p['episodes'][0]}..{p['episodes'][-1]}, dims "
              f"{p['action_dims'][0]}-{p['action_dims'][-1]}): "
              + (f"repaired by {p['repair_offset']:+g}" if p["repaired"] else "kept")
              + f"; {p['why']}")
    return 0


def _int_shift(text: object) -> int:
    from ..core.errors import ConfigError

    # argparse hands `--shift=--` over as a list, not a string
    if isinstance(text, str):
        with contextlib.suppress(ValueError):
            return int(text)
    shown = "--" if isinstance(text, list) else text
    raise ConfigError(f"--shift expects 'auto' or an integer, got {shown!r}")


def _outputs(src: Path, out: str) -> dict[str, list[str]]:
    """A LeRobot input is repaired into an output directory, the rest into a file."""
    from ..io.lerobot import is_lerobot

    return {"out_dirs": [out]} if is_lerobot(src) else {"writes": [out]}


def _write_relabelled(src: Path, dst: Path, shift: int, prov: dict[str, object],
                      args: argparse.Namespace) -> None:
    """A LeRobot directory becomes a LeRobot dataset of the same version; the rest HDF5."""
    from ..io import write_relabelled
    from ..io.load import detect_format

    if src.is_dir() and detect_format(src) == "lerobot":
        from ..io.lerobot_write import write_lerobot_relabelled

        check_paths(args, [str(src)], out_dirs=[dst])
        keys = getattr(args, "state_keys", None)
        write_lerobot_relabelled(src, dst, shift, prov,
                                 action_key=getattr(args, "action_key", None),
                                 overwrite=bool(getattr(args, "overwrite", False)),
                                 state_keys=[k for k in keys.split(",") if k] if keys else None)
        return
    write_relabelled(src, dst, shift, prov)


def cmd_corrupt(args: argparse.Namespace) -> int:
    from ..io.hf_cache import resolve_input

    args.input = resolve_input(args.input)
    check_paths(args, [args.input], **_outputs(Path(args.input), args.output))
    _write_relabelled(Path(args.input), Path(args.output), args.shift,
                      {"operation": "corrupt", "label_shift": args.shift}, args)
    print(f"actsync corrupt: wrote {args.output} (label shift {args.shift:+d}: "
          f"a_t <- a_(t{args.shift:+d}))")
    return 0


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("audit", help="estimate the action-state shift and decide",
                       description="Audit one or more inputs as one corpus.")
    p.add_argument("inputs", nargs="+", metavar="INPUT")
    p.add_argument("--json", metavar="PATH|-", help="write the JSON report (- = stdout)")
    p.add_argument("--html", metavar="PATH",
                   help="also write the report as a self-contained HTML page")
    add_overwrite_option(p, "the --json file")
    add_gate_options(p)
    add_audit_options(p)
    add_input_options(p)
    add_engine_options(p)
    p.set_defaults(func=cmd_audit)

    p = sub.add_parser("repair", help="write a repaired copy when the audit says repair",
                       description="Write a repaired copy only when the audit decides repair "
                                   "(or with --shift N --force). Exit 3 when refused.")
    p.add_argument("input", metavar="INPUT")
    p.add_argument("output", metavar="OUTPUT")
    p.add_argument("--shift", default="auto", metavar="auto|N",
                   help="repair shift r (default auto: the audit's estimate)")
    p.add_argument("--force", action="store_true",
                   help="with --shift N: write even when the audit does not decide repair; "
                        "with --per-*: also repair parts whose own verdict is inspect or warn")
    parts = p.add_argument_group("repair by parts (each part by its own shift, where its "
                                 "own verdict allows it)")
    parts.add_argument("--per-segment", action="store_true",
                       help="each run of constant shift (the report's segments)")
    parts.add_argument("--per-session", action="store_true",
                       help="each session, audited on its own")
    parts.add_argument("--per-channel", action="store_true",
                       help="each channel (the report's channels) by its own shift")
    parts.add_argument("--subframe", action="store_true",
                       help="write interpolated labels at the real-valued shift_subframe "
                            "(default: the integer shift)")
    add_overwrite_option(p)
    add_audit_options(p)
    add_input_options(p)
    p.set_defaults(func=cmd_repair)

    p = sub.add_parser("corrupt", help="inject a label shift (experiments, tests)",
                       description="Write a copy with a_t <- a_(t+K), trimming invalid steps.")
    p.add_argument("input", metavar="INPUT")
    p.add_argument("output", metavar="OUTPUT")
    p.add_argument("--shift", type=int, required=True, metavar="K")
    add_overwrite_option(p)
    p.set_defaults(func=cmd_corrupt)
