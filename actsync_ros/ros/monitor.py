"""The live monitor node."""
from __future__ import annotations

import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    print("actsync monitor: the live node is not built yet", file=sys.stderr)
    return 2
