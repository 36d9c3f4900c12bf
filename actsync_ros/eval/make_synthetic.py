"""Write a deterministic synthetic RoboMimic file.

    python -m actsync_ros.eval.make_synthetic OUT.hdf5
"""
from __future__ import annotations

import sys
from pathlib import Path

from ..core.synthetic import synthetic_corpus
from ..io import demos_from_corpus, write_demos


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python -m actsync_ros.eval.make_synthetic OUT.hdf5", file=sys.stderr)
        return 2
    corpus = synthetic_corpus(150, seed=0)
    write_demos(Path(argv[0]), demos_from_corpus(corpus),
                {"env_name": "Synthetic", "type": 1, "env_kwargs": {"control_freq": 20}},
                provenance={"operation": "synthetic", "seed": 0})
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
