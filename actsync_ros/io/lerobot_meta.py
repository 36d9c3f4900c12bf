"""``meta/`` of a LeRobot dataset: ``info.json`` checked into a record, feature widths and
names, and the warnings for untidy metadata that the data contradict (totals, a v2.x
``data_path`` with v3.0 field names)."""
from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import ReaderError

__all__ = ["LeRobotInfo", "read_info", "feature_width", "feature_names", "count_warnings",
           "template_warnings", "meta_text", "json_object", "strict_int", "VERSIONS"]

VERSIONS = {"v2.0": 2, "v2.1": 2, "v3.0": 3}
#: the most meta/info.json or meta/episodes.jsonl may hold
_META_LIMIT = 64 << 20
_FLOAT_DTYPES = ("float32", "float64", "float16")


@dataclass(frozen=True)
class LeRobotInfo:
    """What ``meta/info.json`` says, validated."""

    root: Path
    raw: Mapping[str, Any]
    version: str
    major: int
    fps: float
    features: Mapping[str, Mapping[str, Any]]
    total_episodes: int
    total_frames: int

    @property
    def period_s(self) -> float:
        return 1.0 / self.fps

    def width(self, key: str) -> int:
        return feature_width(self, key)

    def names(self, key: str) -> list[str] | None:
        return feature_names(self.features[key], self.width(key))


def meta_text(path: Path, what: str) -> str:
    from .paths import read_small_text

    return read_small_text(path, what, limit=_META_LIMIT, error=ReaderError)


def json_object(path: Path, what: str) -> dict[str, Any]:
    """A small JSON file of ``meta/`` holding one object; anything else is a ReaderError."""
    try:
        raw = json.loads(meta_text(path, what))
    except json.JSONDecodeError as err:
        raise ReaderError(f"{path}: not valid JSON ({err.msg} at line {err.lineno})") from err
    if not isinstance(raw, dict):
        raise ReaderError(f"{path}: expected a JSON object")
    return raw


def strict_int(v: Any) -> int | None:
    return int(v) if isinstance(v, int) and not isinstance(v, bool) else None


def read_info(root: Path) -> LeRobotInfo:
    """Parse and check ``meta/info.json``."""
    root = Path(root)
    path = root / "meta" / "info.json"
    if not path.is_file():
        raise ReaderError(f"{path}: no such file; a LeRobot dataset directory has "
                          f"meta/info.json")
    raw = json_object(path, "LeRobot info.json")
    version = raw.get("codebase_version")
    if not isinstance(version, str) or version not in VERSIONS:
        raise ReaderError(f"{path}: unknown codebase_version {version!r}; supported: "
                          f"{', '.join(VERSIONS)}")
    fps = raw.get("fps")
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) \
            or not math.isfinite(fps) or fps <= 0:
        raise ReaderError(f"{path}: fps must be a positive number, got {fps!r}")
    feats = raw.get("features")
    if not isinstance(feats, dict) or not all(isinstance(v, dict) for v in feats.values()):
        raise ReaderError(f"{path}: 'features' must map feature names to objects")
    tot_e, tot_f = strict_int(raw.get("total_episodes")), strict_int(raw.get("total_frames"))
    if tot_e is None or tot_e < 0 or tot_f is None or tot_f < 0:
        raise ReaderError(f"{path}: total_episodes and total_frames must be non-negative "
                          f"integers, got {raw.get('total_episodes')!r} and "
                          f"{raw.get('total_frames')!r}")
    return LeRobotInfo(root, raw, str(version), VERSIONS[str(version)], float(fps), feats,
                       tot_e, tot_f)


def feature_width(info: LeRobotInfo, key: str) -> int:
    where = info.root / "meta" / "info.json"
    if key not in info.features:
        vectors = [k for k, f in info.features.items() if f.get("dtype") in _FLOAT_DTYPES]
        raise ReaderError(f"{where}: no feature {key!r} (float features: "
                          f"{', '.join(vectors) or 'none'})")
    f = info.features[key]
    shape = f.get("shape")
    if f.get("dtype") not in _FLOAT_DTYPES:
        raise ReaderError(f"{where}: feature {key!r} has dtype {f.get('dtype')!r}, not a "
                          f"float vector")
    if not (isinstance(shape, list) and len(shape) == 1 and strict_int(shape[0]) is not None
            and shape[0] >= 1):
        raise ReaderError(f"{where}: feature {key!r} must have a shape [d] with d >= 1, "
                          f"got {shape!r}")
    return int(shape[0])


def feature_names(feature: Mapping[str, Any], width: int) -> list[str] | None:
    """Dimension names: a list, a list holding one list (v2.x), or a dict of one list
    (``{"motors": [...]}``); None when absent or not one name per dimension."""
    names: Any = feature.get("names")
    if isinstance(names, dict) and len(names) == 1:
        names = next(iter(names.values()))
    if isinstance(names, list) and len(names) == 1 and isinstance(names[0], list):
        names = names[0]
    if isinstance(names, list) and len(names) == width and all(isinstance(n, str)
                                                               for n in names):
        return list(names)
    return None


def count_warnings(info: LeRobotInfo, episodes: Sequence[tuple[int, int]]) -> list[str]:
    """Totals in info.json that disagree with an episode index the data agree with: a copy
    cut down from a larger recording often keeps the original's totals. A warning, not an
    error: the episode index and the data are what is read."""
    where = "meta/episodes.jsonl" if info.major == 2 else "meta/episodes"
    frames = sum(n for _, n in episodes)
    out = []
    if len(episodes) != info.total_episodes:
        out.append(f"meta/info.json total_episodes says {info.total_episodes}, {where} and the "
                   f"data hold {len(episodes)} episodes: read as {len(episodes)}")
    if frames != info.total_frames:
        out.append(f"meta/info.json total_frames says {info.total_frames}, {where} and the "
                   f"data hold {frames} frames: read as {frames}")
    return out


#: the names a v2.x ``data_path`` may use for an episode's chunk and file; v2.1 writes
#: ``{episode_chunk}``, some exporters the v3.0 names ``{chunk_index}``/``{file_index}``
_V3_FIELDS = ("chunk_index", "file_index")


def _template_fields(tmpl: str) -> set[str]:
    import string

    try:
        return {f.split(".")[0].split("[")[0] for _, f, _, _ in string.Formatter().parse(tmpl)
                if f}
    except ValueError:
        return set()


def template_warnings(info: LeRobotInfo) -> list[str]:
    """A v2.x ``data_path`` that uses the v3.0 field names, read as v2.1's."""
    tmpl = info.raw.get("data_path")
    if info.major != 2 or not isinstance(tmpl, str):
        return []
    used = [f for f in _V3_FIELDS if f in _template_fields(tmpl)]
    if not used:
        return []
    return [f"meta/info.json data_path {tmpl!r} uses {', '.join('{' + f + '}' for f in used)} "
            f"(v3.0 names) in a {info.version} dataset: read as {{episode_chunk}} = episode "
            f"// chunks_size and one file per episode"]
