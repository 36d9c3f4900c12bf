"""Shared CLI helpers: audit options, config files, output."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from ..core.config import AuditConfig
from ..core.errors import ConfigError

__all__ = ["add_audit_options", "add_input_options", "audit_config", "load_inputs",
           "read_config_file", "refusal", "write_json", "info"]

CONFIG_SECTIONS = ("audit", "bags")


def info(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def add_input_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--state-keys", metavar="K1,K2",
                   help="observation keys used as state (default: robot0_eef_pos)")
    p.add_argument("--state-topic", metavar="T", help="bag/MCAP topic carrying the state")
    p.add_argument("--action-topic", metavar="T", help="bag/MCAP topic carrying the commands")
    p.add_argument("--sessions", metavar="MAP", type=Path,
                   help="JSON/YAML file mapping episode ids to session names")
    p.add_argument("--config", metavar="YAML", type=Path,
                   help="settings file (see config/audit.yaml)")


def add_audit_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--max-shift", type=int, metavar="K", help="search shifts -K..K (default 10)")
    p.add_argument("--estimator", metavar="NAME",
                   help="ridge (default), insample, correlation, vote, random")
    p.add_argument("--tau", type=float, metavar="T",
                   help="confidence needed to inspect or repair (default 0.10)")
    p.add_argument("--seed", type=int, metavar="N", help="seed of the demo-level split")


def read_config_file(path: Path | None) -> dict[str, dict[str, Any]]:
    if path is None:
        return {}
    import yaml

    try:
        doc = yaml.safe_load(Path(path).read_text())
    except OSError as err:
        raise ConfigError(f"{path}: cannot read config ({err.strerror})") from err
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML ({str(err).splitlines()[0]})") from err
    if doc is None:
        return {}
    if not isinstance(doc, dict):
        raise ConfigError(f"{path}: expected a mapping with sections {', '.join(CONFIG_SECTIONS)}")
    unknown = sorted(set(doc) - set(CONFIG_SECTIONS))
    if unknown:
        raise ConfigError(f"{path}: unknown section(s) {', '.join(unknown)}; "
                          f"known: {', '.join(CONFIG_SECTIONS)}")
    for k, v in doc.items():
        if not isinstance(v, dict):
            raise ConfigError(f"{path}: section {k} must be a mapping")
    return doc


def audit_config(args: argparse.Namespace) -> AuditConfig:
    doc = read_config_file(getattr(args, "config", None))
    cfg = AuditConfig.from_mapping(doc.get("audit", {}))
    over = {k: v for k, v in (("max_shift", getattr(args, "max_shift", None)),
                              ("estimator", getattr(args, "estimator", None)),
                              ("tau", getattr(args, "tau", None)),
                              ("seed", getattr(args, "seed", None))) if v is not None}
    return AuditConfig.from_mapping(over, base=cfg) if over else cfg


def load_inputs(args: argparse.Namespace, inputs: list[str]) -> Any:
    from ..io import load

    keys = [k for k in args.state_keys.split(",") if k] if args.state_keys else None
    doc = read_config_file(getattr(args, "config", None))
    return load(*inputs, state_keys=keys, state_topic=args.state_topic,
                action_topic=args.action_topic, sessions=args.sessions,
                bag_config=doc.get("bags"))


def refusal(command: str, report: Any) -> str:
    """The one-line reason a writing command gives when the audit does not decide repair."""
    return (f"actsync {command}: refused, nothing written: decision {report.decision} "
            f"(shift {report.shift:+d}, confidence {report.confidence:.3f}): "
            + "; ".join(report.reasons or ("the corpus is clean",)))


def write_json(obj: Any, dest: str) -> None:
    text = json.dumps(obj, indent=2) + "\n"
    if dest == "-":
        sys.stdout.write(text)
        return
    from ..io.atomic import atomic_output

    with atomic_output(Path(dest)) as tmp:
        tmp.write_text(text)
