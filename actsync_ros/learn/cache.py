"""Trained policies and rollout outcomes on disk, keyed by the content of the training set
(dataset sha256, the exact samples, seed, budget), so a run resumes where it stopped and two
conditions, kinds or runs with identical training sets share one policy."""
from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .bc import BCBudget
from .conditions import ConditionData
from .errors import LearnError

__all__ = ["Cache", "read_json"]


def read_json(path: Path) -> Any:
    """The JSON in ``path``, None when it does not exist."""
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        return None
    except ValueError as err:
        raise LearnError(f"{path}: unreadable JSON ({err}); delete it to start afresh") from err


class Cache:
    """Trained policies and rollout results on disk, keyed by content."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        for sub in ("models", "rollouts", "data"):
            (self.root / sub).mkdir(parents=True, exist_ok=True)

    @staticmethod
    def model_key(dataset_sha: str, data: ConditionData, seed: int, budget: BCBudget) -> str:
        blob = json.dumps({"dataset": dataset_sha, "data": data.digest, "seed": int(seed),
                           "budget": budget.to_dict(), "steps_factor": data.steps_factor},
                          sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:24]

    def model_path(self, key: str) -> Path:
        return self.root / "models" / f"{key}.npz"

    def data_path(self, name: str) -> Path:
        """Where a derived dataset (the corrupted copy the audit reads) is kept."""
        return self.root / "data" / name

    def rollout_path(self, key: str, horizon: int) -> Path:
        return self.root / "rollouts" / f"{key}-h{horizon}.json"

    def rollouts(self, key: str, horizon: int) -> dict[int, tuple[bool, int]]:
        raw = read_json(self.rollout_path(key, horizon)) or {}
        return {int(s): (bool(v[0]), int(v[1])) for s, v in raw.items()}

    def save_rollouts(self, key: str, horizon: int, done: Mapping[int, tuple[bool, int]]
                      ) -> None:
        from ..io.atomic import write_json

        write_json({str(s): [bool(v[0]), int(v[1])] for s, v in sorted(done.items())},
                   self.rollout_path(key, horizon), indent=1)
