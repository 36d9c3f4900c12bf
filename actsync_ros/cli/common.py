"""Shared CLI helpers: audit options, config files, output."""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..core.config import AuditConfig
from ..core.errors import ConfigError

__all__ = ["add_audit_options", "add_input_options", "Settings", "command_settings", "load_inputs",
           "read_config_file", "refusal", "write_json", "info", "add_overwrite_option",
           "check_paths", "baseline_refusal", "DEFAULT_ESTIMATOR", "add_engine_options",
           "engine_options", "reader_settings", "stream_plan"]

CONFIG_SECTIONS = ("audit", "bags")
#: the audit options of the command line, named as the AuditConfig fields they set
AUDIT_FLAGS = ("max_shift", "estimator", "tau", "seed", "action_model", "max_shift_s",
               "expected_shift", "expected_shift_s", "channels")
#: the one estimator whose confidence the decision ladder is calibrated for
DEFAULT_ESTIMATOR = "ridge"


def info(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def add_input_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--state-keys", metavar="K1,K2",
                   help="observation keys used as state (default: robot0_eef_pos)")
    p.add_argument("--state-topic", metavar="T", help="bag/MCAP topic carrying the state")
    p.add_argument("--action-topic", metavar="T", help="bag/MCAP topic carrying the commands")
    p.add_argument("--action-key", metavar="FEATURE",
                   help="LeRobot action feature (default: action; FEATURE:NAME+NAME picks "
                        "dimensions by name, fnmatch patterns)")
    p.add_argument("--sessions", metavar="MAP", type=Path,
                   help="JSON/YAML file mapping episode ids to session names")
    p.add_argument("--config", metavar="YAML", type=Path,
                   help="settings file (see config/audit.yaml)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress bar while reading (it shows only on a terminal, after 2 s)")


def add_audit_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--max-shift", type=int, metavar="K",
                   help="search shifts -K..K frames (default: 0.5 s worth, or 10 when the "
                        "period is unknown)")
    p.add_argument("--estimator", metavar="NAME",
                   help="ridge (default), insample, correlation, vote, random")
    p.add_argument("--tau", type=float, metavar="T",
                   help="confidence needed to inspect or repair (default 0.10)")
    p.add_argument("--seed", type=int, metavar="N", help="seed of the demo-level split")
    p.add_argument("--action-model", choices=("auto", "delta", "target"),
                   help="what the actions are: delta commands, absolute position targets, or "
                        "auto (default: target when state and action name the same "
                        "dimensions and it fits better)")
    p.add_argument("--channels", metavar="SPEC",
                   help="groups of action dimensions audited apart, each with the state it "
                        "drives: NAME=DIMS[:STATE_KEYS];... e.g. "
                        "\"arm=0-5:robot0_eef_pos;gripper=6:robot0_gripper_qpos\" (default: "
                        "the input's own, e.g. arm and gripper for 7-D RoboMimic actions); "
                        "the first is the top level")
    p.add_argument("--max-shift-s", type=float, metavar="S",
                   help="search range in seconds when the period is known (default 0.5; "
                        "--max-shift K overrides)")
    p.add_argument("--expected-shift", type=int, metavar="N",
                   help="target data: the offset (frames) the robot is expected to show; "
                        "decisions become relative to it")
    p.add_argument("--expected-shift-s", type=float, metavar="S",
                   help="the same in seconds")


def add_engine_options(p: argparse.ArgumentParser) -> None:
    """Where the audit runs (docs/scale.md): the engine, its workers, the cache, bad shards."""
    p.add_argument("--engine", choices=("local", "ray"), default="local",
                   help="local (default: this process; --workers N reads in a process pool) "
                        "or ray (a local Ray runtime, or the cluster at --ray-address)")
    p.add_argument("--workers", type=int, default=1, metavar="N",
                   help="parallel workers (default 1)")
    p.add_argument("--ray-address", metavar="ADDR",
                   help="with --engine ray: the cluster to join (e.g. 10.0.0.1:6379 after "
                        "`ray start --head`); default: start a local runtime")
    p.add_argument("--cache", metavar="DIR",
                   help="keep each input's decoded episodes in DIR, keyed by its content and "
                        "the reader settings; a later audit reads only new or changed inputs")
    p.add_argument("--cache-max-gb", type=float, default=20.0, metavar="GB",
                   help="bound on the cache directory (default 20; oldest entries go first)")
    p.add_argument("--skip-bad", action="store_true",
                   help="go on without inputs that cannot be read, listing them in the "
                        "report (input_meta.skipped); default: stop with exit 2")
    p.add_argument("--per-episode", action="store_true",
                   help="include one row per episode in the JSON report (id, session, steps)")
    p.add_argument("--stream", choices=("auto", "on", "off"), default="auto",
                   help="audit one LeRobot dataset or RoboMimic HDF5 file part by part, "
                        "reading row groups (demos) again for each pass, so that memory "
                        "does not grow with the corpus (auto, the default: when its state and "
                        "action values exceed 256 MiB as float64)")
    p.add_argument("--part-frames", type=int, default=None, metavar="N",
                   help="with a streamed audit: frames per part (default 262144; memory "
                        "grows with it)")


def engine_options(args: argparse.Namespace) -> Any:
    """The engine settings of an `actsync audit` command line, checked."""
    import math

    from ..engine import EngineOptions

    workers = getattr(args, "workers", 1)
    if workers < 1:
        raise ConfigError(f"--workers expects an integer >= 1, got {workers}")
    gb = getattr(args, "cache_max_gb", 20.0)
    if not (math.isfinite(gb) and gb > 0):
        raise ConfigError(f"--cache-max-gb expects a number > 0, got {gb}")
    if getattr(args, "ray_address", None) and getattr(args, "engine", "local") != "ray":
        raise ConfigError("--ray-address needs --engine ray")
    return EngineOptions(engine=getattr(args, "engine", "local"), workers=workers,
                         ray_address=getattr(args, "ray_address", None),
                         cache_dir=getattr(args, "cache", None), cache_max_gb=gb,
                         skip_bad=bool(getattr(args, "skip_bad", False)))


@dataclass(frozen=True)
class Settings:
    """One command line's reader and audit settings, built once by `command_settings` from
    the namespace and the ``--config`` file (read and validated once); the command functions
    pass this record on, not the namespace."""

    state_keys: tuple[str, ...] | None  # the state features to read (None: the reader's own)
    state_topic: str | None
    action_topic: str | None
    action_key: str | None
    sessions: Path | None               # the session map file
    bag_config: dict[str, Any] | None   # the ``bags:`` section (checked by the bag reader)
    progress: bool
    audit: AuditConfig | None           # None: the command does not audit

    def reader(self) -> dict[str, Any]:
        """The readers' keyword arguments (as `load_inputs` passes them)."""
        return {"state_keys": None if self.state_keys is None else list(self.state_keys),
                "state_topic": self.state_topic, "action_topic": self.action_topic,
                "bag_config": self.bag_config, "action_key": self.action_key}

    def audit_config(self) -> AuditConfig:
        if self.audit is None:
            raise AssertionError("these settings were built without the audit's")
        return self.audit


def command_settings(args: argparse.Namespace, *, audit: bool = True) -> Settings:
    """The `Settings` of a command line: its ``--config`` file read once, its audit settings
    (when ``audit``) checked once, the state features its channels need."""
    doc = read_config_file(getattr(args, "config", None))
    section = doc.get("audit", {})
    cfg = _audit_config(args, section) if audit else None
    keys = _state_keys(args, section)
    return Settings(state_keys=None if keys is None else tuple(keys),
                    state_topic=getattr(args, "state_topic", None),
                    action_topic=getattr(args, "action_topic", None),
                    action_key=getattr(args, "action_key", None),
                    sessions=getattr(args, "sessions", None), bag_config=doc.get("bags"),
                    progress=not getattr(args, "quiet", False), audit=cfg)


def stream_plan(args: argparse.Namespace, opts: Any, settings: Settings) -> Any:
    """The streamed read of ``actsync audit``'s input (`io.stream.open_stream`), or None when
    the corpus is read into memory: ``--stream on``, or ``auto`` and a single LeRobot or
    RoboMimic input larger than `io.stream.STREAM_BYTES`, with the local engine and no
    cache."""
    mode = getattr(args, "stream", "off")
    if mode == "off":
        return None
    from ..io.formats import detect_format
    from ..io.load import _input_path
    from ..io.stream import (PART_FRAMES, STREAM_BYTES, STREAM_FORMATS, decoded_bytes,
                             open_stream)

    why = None
    if len(args.inputs) != 1:
        why = "a single input"
    elif opts.engine != "local" or opts.cache_dir is not None:
        why = "the local engine and no --cache"
    path = _input_path(args.inputs[0]) if why is None else None
    if path is not None and detect_format(path) not in STREAM_FORMATS:
        why = "a LeRobot dataset or a RoboMimic HDF5 file"
    if why is not None:
        if mode == "on":
            raise ConfigError(f"--stream on needs {why}; leave --stream out (auto) or pass "
                              f"--stream off")
        return None
    if path is None:
        return None
    reader, smap = reader_settings(settings)
    stream_settings = {"state_keys": reader["state_keys"], "action_key": reader["action_key"]}
    frames = getattr(args, "part_frames", None)
    if frames is not None and frames < 1:
        raise ConfigError(f"--part-frames expects an integer >= 1, got {frames}")
    if mode == "auto" and (decoded_bytes(path, stream_settings) or 0) < STREAM_BYTES:
        return None
    return open_stream(path, stream_settings, part_frames=frames or PART_FRAMES,
                       session_map=smap)


def reader_settings(settings: Settings) -> tuple[dict[str, Any], Any]:
    """The readers' keyword arguments (as `load_inputs` passes them) and the session map
    (None when not given)."""
    from ..io.load import load_session_map

    smap = None if settings.sessions is None else load_session_map(Path(settings.sessions))
    return settings.reader(), smap


def read_config_file(path: Path | None) -> dict[str, dict[str, Any]]:
    if path is None:
        return {}
    import yaml

    from ..io.paths import read_small_text

    text = read_small_text(path, "config file", error=ConfigError)
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML ({str(err).splitlines()[0]})") from err
    except RecursionError as err:
        raise ConfigError(f"{path}: not a config file (YAML nested too deeply)") from err
    except ValueError as err:  # a YAML scalar that cannot be built: 2001-02-30, a 5000-digit int
        raise ConfigError(f"{path}: not valid YAML ({str(err).splitlines()[0][:120]})") from err
    if doc is None:
        return {}
    if not isinstance(doc, dict):
        raise ConfigError(f"{path}: expected a mapping with sections {', '.join(CONFIG_SECTIONS)}")
    unknown = sorted(k if isinstance(k, str) and k.isidentifier() else repr(k)[:40]
                     for k in doc if k not in CONFIG_SECTIONS)
    if unknown:
        raise ConfigError(f"{path}: unknown section(s) {', '.join(unknown)}; "
                          f"known: {', '.join(CONFIG_SECTIONS)}")
    for k, v in doc.items():
        if not isinstance(v, dict):
            raise ConfigError(f"{path}: section {k} must be a mapping")
    return doc


def _audit_config(args: argparse.Namespace, section: dict[str, Any]) -> AuditConfig:
    """The config file's ``audit:`` section with the command line's audit options over it."""
    cfg = AuditConfig.from_mapping(section)
    over = {k: v for k in AUDIT_FLAGS if (v := getattr(args, k, None)) is not None}
    return AuditConfig.from_mapping(over, base=cfg) if over else cfg


def load_inputs(settings: Settings, inputs: list[str]) -> Any:
    from .. import load  # with the simulator's raw robosuite reader plugged in

    return load(*inputs, sessions=settings.sessions, progress=settings.progress,
                **settings.reader())


def _state_keys(args: argparse.Namespace, section: dict[str, Any]) -> list[str] | None:
    """The state features to read: ``--state-keys`` and those the channels name
    (``--channels``, else ``channels`` in the config file's ``audit:`` section). Without
    ``--state-keys``, a channel that names no state feature means the reader's default, so
    then nothing is added (the reader reads its default, and RoboMimic its gripper state)."""
    raw = getattr(args, "state_keys", None)
    keys = [k for k in raw.split(",") if k] if raw else None
    spec = getattr(args, "channels", None)
    if spec is None:
        spec = section.get("channels")
    if not isinstance(spec, str) or not spec:
        return keys
    from ..core.channels import parse_channels

    groups = parse_channels(spec)
    if keys is None and any(not g.state_keys for g in groups):
        return None  # a channel on the default state features: read those
    out = list(keys or [])
    for g in groups:
        out.extend(k for k in g.state_keys if k not in out)
    return out


def refusal(command: str, report: Any) -> str:
    """The one-line reason a writing command gives when the audit does not decide repair;
    a non-zero estimate also says how to write it after review."""
    reasons = list(report.reasons or ("the corpus is clean",))
    if (command == "repair" and report.decision in ("warn", "inspect") and report.shift != 0
            and not any("--force" in r for r in reasons)):
        reasons.append(f"to write it after review: --shift {report.shift} --force")
    return (f"actsync {command}: refused, nothing written: decision {report.decision} "
            f"(shift {report.shift:+d}, confidence {report.confidence:.3f}): "
            + "; ".join(reasons))


def baseline_refusal(command: str, cfg: AuditConfig) -> str | None:
    """The refusal line when ``cfg`` names a baseline estimator: only the default one's
    confidence means what the decision ladder assumes, so only it may write unattended."""
    if cfg.estimator == DEFAULT_ESTIMATOR:
        return None
    return (f"actsync {command}: refused, nothing written: estimator {cfg.estimator} is a "
            f"baseline for ablations and its confidence is not calibrated for the repair "
            f"decision; only the default estimator ({DEFAULT_ESTIMATOR}) writes automatically "
            f"(see its estimate with `actsync audit --estimator {cfg.estimator}`; write a "
            f"reviewed shift with --shift N --force)")


def add_overwrite_option(p: argparse.ArgumentParser, what: str = "OUTPUT") -> None:
    p.add_argument("--overwrite", action="store_true",
                   help=f"replace {what} if it exists (an input is never replaced)")


def check_paths(args: argparse.Namespace, inputs: list[str] | tuple[str, ...],
                writes: list[Any] | tuple[Any, ...] = (),
                out_dirs: list[Any] | tuple[Any, ...] = ()) -> None:
    """The one rule for outputs (see ``io.paths.check_outputs``), with the command's config
    file and session map counted as inputs and its ``--overwrite`` flag."""
    from ..io.paths import check_outputs

    reads = [*inputs, getattr(args, "config", None), getattr(args, "sessions", None)]
    check_outputs(reads, writes, overwrite=bool(getattr(args, "overwrite", False)),
                  out_dirs=out_dirs)


def write_json(obj: Any, dest: str) -> None:
    """``obj`` as indented JSON on stdout (``-``) or in a file (``io.atomic.write_json``)."""
    if dest == "-":
        sys.stdout.write(json.dumps(obj, indent=2) + "\n")
        return
    from ..io.atomic import write_json as write_file

    write_file(obj, Path(dest))
