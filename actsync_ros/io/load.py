"""Load any supported input into one Corpus; formats are detected from content and suffix."""
from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ..core.corpus import Corpus, Episode
from .errors import ReaderError

__all__ = ["load", "detect_format", "FORMATS", "apply_session_map"]

_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"


def detect_format(path: Path) -> str:
    """One of robomimic, robosuite-raw, rosbag2, mcap, ros1bag."""
    path = Path(path)
    if not path.exists():
        raise ReaderError(f"{path}: no such file or directory")
    if path.is_dir():
        marks = ("metadata.yaml",)
        if any((path / m).exists() for m in marks) or any(path.glob("*.mcap")) \
                or any(path.glob("*.db3")):
            return "rosbag2"
        raise ReaderError(f"{path}: directory is not a ROS 2 bag "
                          f"(no metadata.yaml, .mcap or .db3)")
    with open(path, "rb") as fh:
        head = fh.read(16)
    if head.startswith(_HDF5_MAGIC):
        from .robomimic import is_raw_robosuite, open_hdf5

        with open_hdf5(path) as f:
            return "robosuite-raw" if is_raw_robosuite(f) else "robomimic"
    if head.startswith(b"\x89MCAP"):
        return "mcap"
    if head.startswith(b"#ROSBAG V2.0"):
        return "ros1bag"
    if head.startswith(b"SQLite format 3"):
        return "rosbag2"
    raise ReaderError(f"{path}: unsupported input (not RoboMimic/robosuite HDF5, a ROS 2 bag "
                      f"directory, .mcap or ROS 1 .bag)")


def _read_robomimic(path: Path, **kw: Any) -> Corpus:
    from .robomimic import read_robomimic

    return read_robomimic(path, state_keys=kw.get("state_keys"), session=kw.get("session"))


def _read_raw(path: Path, **kw: Any) -> Corpus:
    try:
        from ..sim.replay import read_raw_robosuite
    except ImportError as err:
        raise ReaderError(f"{path}: raw robosuite demos need the simulator adapter "
                          f"(install robosuite==1.5.2 mujoco==3.3.7): {err}") from err
    return read_raw_robosuite(path, session=kw.get("session"))


def _read_bag(path: Path, **kw: Any) -> Corpus:
    try:
        from .bags import read_bag
    except ImportError as err:
        raise ReaderError(f"{path}: bag support is not available ({err}); install rosbags "
                          f"and mcap-ros2-support") from err
    return read_bag(path, state_topic=kw.get("state_topic"), action_topic=kw.get("action_topic"),
                    session=kw.get("session"), config=kw.get("bag_config"))


FORMATS: dict[str, Callable[..., Corpus]] = {
    "robomimic": _read_robomimic,
    "robosuite-raw": _read_raw,
    "rosbag2": _read_bag,
    "mcap": _read_bag,
    "ros1bag": _read_bag,
}


def apply_session_map(corpus: Corpus, mapping: Mapping[str, str]) -> Corpus:
    """Assign sessions from a mapping of episode id (``demo_3`` or ``file.hdf5:demo_3``) or
    input stem to session name; unmapped episodes keep theirs."""
    eps = []
    for e in corpus.episodes:
        sess = mapping.get(e.episode_id, mapping.get(e.session, e.session))
        eps.append(Episode(states=e.states, actions=e.actions, episode_id=e.episode_id,
                           session=str(sess), timestamps=e.timestamps))
    return corpus.with_episodes(eps)


def load_session_map(path: Path) -> dict[str, str]:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise ReaderError(f"{path}: cannot read session map ({err.strerror})") from err
    try:
        data = json.loads(text) if path.suffix == ".json" else _yaml(text)
    except ValueError as err:
        raise ReaderError(f"{path}: session map is not valid JSON/YAML ({err})") from err
    if not isinstance(data, dict):
        raise ReaderError(f"{path}: session map must map episode ids to session names")
    return {str(k): str(v) for k, v in data.items()}


def _yaml(text: str) -> Any:
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ValueError(str(err)) from err


def _merge_meta(metas: Sequence[Mapping[str, object]]) -> dict[str, object]:
    """Reader metadata of several inputs: lists are concatenated, other values keep the first."""
    out: dict[str, object] = {}
    for m in metas:
        for k, v in m.items():
            prev = out.get(k)
            if isinstance(prev, list) and isinstance(v, list):
                out[k] = [*prev, *v]
            elif k not in out:
                out[k] = list(v) if isinstance(v, list) else v
    return out


def load(*inputs: str | Path, state_keys: Sequence[str] | None = None,
         state_topic: str | None = None, action_topic: str | None = None,
         sessions: Mapping[str, str] | str | Path | None = None,
         bag_config: Mapping[str, Any] | None = None) -> Corpus:
    """Read inputs into one corpus. With several inputs and no per-episode session attribute,
    each input is its own session (named by its file stem)."""
    if not inputs:
        raise ReaderError("no input given")
    parts: list[Corpus] = []
    for raw in inputs:
        path = Path(raw)
        fmt = detect_format(path)
        parts.append(FORMATS[fmt](path, state_keys=state_keys, state_topic=state_topic,
                                  action_topic=action_topic, bag_config=bag_config))
    keys = parts[0].state_keys
    for p in parts[1:]:
        if p.state_keys != keys:
            raise ReaderError(f"inputs disagree on state features: {keys} vs {p.state_keys}; "
                              f"pass --state-keys")
    periods = {p.period_s for p in parts if p.period_s is not None}
    period = periods.pop() if len(periods) == 1 else None
    if len(parts) > 1:
        eps = []
        for p, raw in zip(parts, inputs):
            for e in p.episodes:
                eps.append(Episode(states=e.states, actions=e.actions,
                                   episode_id=f"{Path(raw).name}:{e.episode_id}",
                                   session=e.session, timestamps=e.timestamps))
    else:
        eps = list(parts[0].episodes)
    corpus = Corpus(tuple(eps), keys, period, tuple(str(i) for i in inputs),
                    _merge_meta([p.meta for p in parts]))
    if sessions is not None:
        mapping = sessions if isinstance(sessions, Mapping) else load_session_map(Path(sessions))
        corpus = apply_session_map(corpus, mapping)
    return corpus
