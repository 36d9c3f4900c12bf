"""Load any supported input into one Corpus; formats are detected from content and suffix."""
from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from ..core.corpus import Corpus
from .errors import ReaderError
from .formats import detect_format

__all__ = ["load", "detect_format", "FORMATS", "apply_session_map", "session_names",
           "register_reader"]

def _read_robomimic(path: Path, **kw: Any) -> Corpus:
    from .robomimic import read_robomimic

    return read_robomimic(path, state_keys=kw.get("state_keys"), session=kw.get("session"))


#: readers that live above ``io`` (the raw robosuite replay needs the simulator adapter):
#: they register themselves with :func:`register_reader` when their package is imported
_PLUGINS: dict[str, Callable[..., Corpus]] = {}


def register_reader(fmt: str, reader: Callable[..., Corpus]) -> None:
    """Let a package above ``io`` read one input format (``sim`` registers raw robosuite
    demos, so ``io`` never imports the simulator)."""
    _PLUGINS[fmt] = reader


def _read_raw(path: Path, **kw: Any) -> Corpus:
    reader = _PLUGINS.get("robosuite-raw")
    if reader is None:
        raise ReaderError(f"{path}: raw robosuite demos are replayed in the simulator: read "
                          f"them with `actsync` or `actsync_ros.load` (which plug the replay "
                          f"in), or import actsync_ros.sim.replay first")
    return reader(path, session=kw.get("session"))


def _read_bag(path: Path, **kw: Any) -> Corpus:
    try:
        from .bags import read_bag
    except ImportError as err:
        raise ReaderError(f"{path}: bag support is not available ({err}); reinstall "
                          f"actsync_ros (pip install actsync_ros brings rosbags)") from err
    return read_bag(path, state_topic=kw.get("state_topic"), action_topic=kw.get("action_topic"),
                    session=kw.get("session"), config=kw.get("bag_config"),
                    progress=kw.get("progress", True))


def _read_lerobot(path: Path, **kw: Any) -> Corpus:
    from .lerobot import read_lerobot

    return read_lerobot(path, state_keys=kw.get("state_keys"), action_key=kw.get("action_key"),
                        session=kw.get("session"))


FORMATS: dict[str, Callable[..., Corpus]] = {
    "lerobot": _read_lerobot,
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
        eps.append(replace(e, session=str(sess)))
    return corpus.with_episodes(eps)


def load_session_map(path: Path) -> dict[str, str]:
    from .paths import read_small_text

    path = Path(path)
    text = read_small_text(path, "session map")  # bounded; a FIFO or device is refused
    try:
        data = json.loads(text) if path.suffix == ".json" else _yaml(text)
    except (ValueError, RecursionError) as err:
        why = (str(err).splitlines() or [type(err).__name__])[0][:200]
        raise ReaderError(f"{path}: session map is not valid JSON/YAML ({why})") from err
    if not isinstance(data, dict):
        raise ReaderError(f"{path}: session map must map episode ids to session names")
    for k, v in data.items():  # str() of a YAML alias bomb would never end
        if not isinstance(k, str | int) or not isinstance(v, str | int | float):
            raise ReaderError(f"{path}: session map entry {str(k)[:40]!r} must map an "
                              f"episode id to a session name, got {type(v).__name__}")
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


def session_names(inputs: Sequence[str | Path]) -> tuple[list[str], list[bool]]:
    """One distinct session name per input, and whether it differs from the input's stem.

    An input is named by its file stem. Inputs whose stems collide (``lift.mcap lift.bag``,
    ``a/x.hdf5 b/x.hdf5``) are named instead by the shortest tail of their paths that tells
    them apart (``lift.mcap``, ``a/x.hdf5``); the same path given twice gets ``#2``, ``#3``.
    """
    paths = [Path(p) for p in inputs]
    stems = [p.stem or p.name or p.resolve().name for p in paths]
    names = list(stems)
    for stem in {s for s in stems if stems.count(s) > 1}:
        group = [i for i, s in enumerate(stems) if s == stem]
        parts = [paths[i].resolve().parts for i in group]
        depth = max(len(x) for x in parts)
        for n in range(1, depth + 1):
            tails = ["/".join(x[-n:]) for x in parts]
            if len(set(tails)) == len(tails):
                break
        for i, tail in zip(group, tails):
            names[i] = tail
    seen: dict[str, int] = {}
    for i, name in enumerate(names):  # the same input given more than once
        seen[name] = seen.get(name, 0) + 1
        if seen[name] > 1:
            names[i] = f"{name}#{seen[name]}"
    return names, [n != s for n, s in zip(names, stems)]


def _input_path(raw: object) -> Path:
    """An input as a path; ``hf://datasets/ORG/NAME`` is found in the local Hugging Face
    cache (``io.hf_cache``)."""
    if not isinstance(raw, (str, Path)) or not str(raw):
        raise ReaderError(f"an input must be a file or directory path, got {raw!r:.60}")
    from .hf_cache import resolve_input

    return Path(resolve_input(raw) if isinstance(raw, str) else raw)


def load(*inputs: str | Path, state_keys: Sequence[str] | str | None = None,
         state_topic: str | None = None, action_topic: str | None = None,
         sessions: Mapping[str, str] | str | Path | None = None,
         bag_config: Mapping[str, Any] | None = None, action_key: str | None = None,
         progress: bool = True) -> Corpus:
    """Read one or more inputs (any supported format, detected from content) into one corpus.

    - ``state_keys`` (None): the observation keys used as state, a list or ``"k1,k2"``;
      None picks ``robot0_eef_pos`` (or another ``*eef_pos``).
    - ``state_topic``, ``action_topic`` (None): bag/MCAP topics of the state and the
      commands; None picks them by message type.
    - ``sessions`` (None): a mapping, or a JSON/YAML file, of episode id (``demo_3`` or
      ``file.hdf5:demo_3``) or input session name to session name.
    - ``bag_config`` (None): the ``bags:`` section of a settings file, as a mapping.
    - ``action_key`` (None): the action feature of a LeRobot dataset (None: ``action``).
    - ``progress`` (True): a progress bar on stderr for reads longer than two seconds (never
      when stderr is not a terminal).

    Sessions: an episode's own ``session`` attribute wins; otherwise each input is one session
    named by its file stem, and inputs whose stems collide are named by the shortest path tail
    that tells them apart (``lift.mcap`` and ``lift.bag``; ``a/x.hdf5`` and ``b/x.hdf5``), so
    two inputs are never merged into one session silently. ``corpus.meta["session_names"]``
    lists the name given to each input. With several inputs, episode ids are prefixed
    ``<file name>:`` (by the session name where file names collide).

    Raises `ReaderError` for a missing, unsupported or malformed input, `CorpusError` for
    content that cannot form a corpus, `ConfigError` for a bad ``bag_config``. No auditing.
    """
    if not inputs:
        raise ReaderError("no input given")
    paths = [_input_path(raw) for raw in inputs]
    if isinstance(state_keys, str):
        state_keys = [k for k in state_keys.split(",") if k.strip()]
    names, renamed = session_names(paths)
    several = len(paths) > 1
    parts: list[Corpus] = []
    for path, name, moved in zip(paths, names, renamed):
        fmt = detect_format(path)
        parts.append(FORMATS[fmt](path, state_keys=state_keys, state_topic=state_topic,
                                  action_topic=action_topic, bag_config=bag_config,
                                  action_key=action_key, session=name if moved else None,
                                  progress=progress))
    keys = parts[0].state_keys
    for p in parts[1:]:
        if p.state_keys != keys:
            raise ReaderError(f"inputs disagree on state features: {keys} vs {p.state_keys}; "
                              f"pass --state-keys")
    periods = {p.period_s for p in parts if p.period_s is not None}
    period = periods.pop() if len(periods) == 1 else None
    if several:
        eps = []
        for p, path, name, moved in zip(parts, paths, names, renamed):
            prefix = name if moved else path.name
            for e in p.episodes:
                eps.append(replace(e, episode_id=f"{prefix}:{e.episode_id}"))
    else:
        eps = list(parts[0].episodes)
    meta = _merge_meta([p.meta for p in parts])
    if several:
        meta["session_names"] = [
            {"input": str(path), "session": name,
             "named_by": "path (stems collide)" if moved else "file stem"}
            for path, name, moved in zip(paths, names, renamed)]
    corpus = Corpus(tuple(eps), keys, period, tuple(str(i) for i in inputs), meta)
    if sessions is not None:
        mapping = sessions if isinstance(sessions, Mapping) else load_session_map(Path(sessions))
        corpus = apply_session_map(corpus, mapping)
    return corpus
