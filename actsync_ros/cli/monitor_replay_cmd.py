"""`actsync monitor-replay INPUT`: rehearse a live monitoring session offline, no ROS needed."""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..core import ConfigError
from .common import add_input_options, check_paths, command_settings, load_inputs, write_json

__all__ = ["register", "node_parameters"]


def node_parameters(path: Path) -> dict[str, Any]:
    """The ``ros__parameters`` of the node's params file (``actsync_monitor`` or the only
    node in it)."""
    import yaml

    from ..io.paths import read_small_text

    text = read_small_text(path, "params file", error=ConfigError)
    try:
        doc = yaml.safe_load(text)
    except (yaml.YAMLError, ValueError, RecursionError) as err:
        raise ConfigError(f"{path}: not valid YAML ({str(err).splitlines()[0][:120]})"
                          ) from err
    nodes = doc if isinstance(doc, dict) else {}
    node = nodes.get("actsync_monitor", next(iter(nodes.values())) if len(nodes) == 1 else None)
    params = node.get("ros__parameters") if isinstance(node, dict) else None
    if not isinstance(params, dict):
        raise ConfigError(f"{path}: not a ROS 2 params file: expected actsync_monitor: "
                          f"ros__parameters: {{...}} (see config/monitor.yaml)")
    return params


def _params(args: argparse.Namespace, period: float) -> dict[str, Any]:
    from ..eval.monitor_replay import monitor_params
    from ..monitor.config import parse_parameters

    if args.params_file is None:
        params = monitor_params(**{"arm.control_period_s": period})
    else:
        params = node_parameters(Path(args.params_file))
    cfg = parse_parameters(params)        # the node's checks: a typo is an error here too
    first = cfg.sessions[0].name
    # one session is replayed: the file's first
    keep = {k: v for k, v in params.items()
            if "." not in k or k.split(".", 1)[0] == first}
    keep["sessions"] = [first]
    return keep


def cmd_monitor_replay(args: argparse.Namespace) -> int:
    from ..eval.monitor_replay import corpus_episodes, rehearse, summarize

    if (args.change_at is None) != (args.change_to is None):
        raise ConfigError("--change-at and --change-to go together: give both, e.g. "
                          "--change-at 600 --change-to 3")
    if not args.minutes > 0:
        raise ConfigError(f"--minutes must be > 0, got {args.minutes}")
    if args.change_at is not None and not 0 <= args.change_at < args.minutes * 60:
        raise ConfigError(f"--change-at {args.change_at:g} s lies outside the "
                          f"{args.minutes:g} min replayed")
    check_paths(args, [args.input, *([args.params_file] if args.params_file else [])],
                writes=[args.json] if args.json and args.json != "-" else [])
    corpus = load_inputs(command_settings(args, audit=False), [args.input])
    period = corpus.period_s or 0.05
    params = _params(args, period)
    for k in (args.lead, args.change_to):
        limit = int(params.get("max_shift", 10))
        if k is not None and abs(k) >= limit:
            raise ConfigError(f"a lead of {k} frames lies outside the monitor's search range "
                              f"±{limit - 1} (max_shift {limit})")
    rows, switch = rehearse(corpus_episodes(corpus), period, params, minutes=args.minutes,
                            lead=args.lead, change_at=args.change_at,
                            change_to=args.change_to, seed=args.seed)
    doc = summarize(rows, lead=args.lead, switch=switch, change_to=args.change_to)
    out = print if args.json != "-" else _stderr
    last = None
    for a in doc["audits"]:
        if a["level"] != last:
            out(f"{a['t']:8.1f} s  {a['level']:<5}  {a['message']}")
            last = a["level"]
    s = doc["summary"]
    levels = ", ".join(f"{k} {v}" for k, v in sorted(s["levels"].items()))
    shown = ", ".join(f"{k} ({v})" for k, v in sorted(s["shifts_after_warm_up"].items(),
                                                      key=lambda kv: -kv[1]))
    out(f"actsync monitor-replay: {s['n_audits']} audits over {s['stream_s'] / 60:.1f} min "
        f"of stream: {levels}; {s['level_changes']} level changes "
        f"({s['level_changes_per_hour']:.2f}/h); shift shown after 60 s: {shown or 'none'}")
    if args.lead:
        warn = s["first_correct_warn_s"]
        out(f"  first WARN with shift {-args.lead:+d}: "
            f"{'never' if warn is None else f'{warn:.0f} s'}")
    if switch is not None:
        err = s["error_after_change_s"]
        out(f"  lead changed to {args.change_to} at {switch:.0f} s: ERROR "
            f"{'never' if err is None else f'{err:.0f} s after'}")
    if args.json:
        write_json(doc, args.json)
    return 0


def _stderr(text: str) -> None:
    import sys

    print(text, file=sys.stderr)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "monitor-replay", help="rehearse the live monitor offline on recorded episodes",
        description="Replay the episodes of INPUT (any input `actsync audit` reads) as timed "
                    "state and command streams, cycled in random orders, through the live "
                    "monitor's own session logic and parameters (no ROS), as fast as the "
                    "audits run. Prints each level change and a summary.")
    p.add_argument("input", metavar="INPUT")
    add_input_options(p)
    p.add_argument("--lead", type=int, default=0, metavar="K",
                   help="commands lead the state by K control steps (default 0)")
    p.add_argument("--change-at", type=float, metavar="S",
                   help="stream second from which the lead is --change-to (the first "
                        "episode starting then)")
    p.add_argument("--change-to", type=int, metavar="K", help="the lead after --change-at")
    p.add_argument("--minutes", type=float, default=20.0, metavar="M",
                   help="stream time replayed (default 20)")
    p.add_argument("--params-file", metavar="YAML",
                   help="the node's params file (default: config/monitor.yaml's settings on "
                        "one session at the input's period)")
    p.add_argument("--seed", type=int, default=0, metavar="N",
                   help="seed of the episode orders (default 0)")
    p.add_argument("--json", metavar="PATH|-",
                   help="write the actsync.monitor_replay/1 document (- for stdout)")
    p.set_defaults(func=cmd_monitor_replay)
