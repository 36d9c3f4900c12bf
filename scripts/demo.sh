#!/usr/bin/env bash
# The main job on the bundled sample: audit the clean data, inject a +4 label shift, audit it,
# repair it, and audit the repaired copy. Every step is the command a user would type.
set -euo pipefail
cd "$(dirname "$0")/.."
ACTSYNC=.venv/bin/actsync
OUT=${OUT:-out/demo}
mkdir -p "$OUT"
SAMPLE=$(.venv/bin/python -c "from actsync_ros.data import sample_path; print(sample_path())" 2>/dev/null || true)
if [ -z "$SAMPLE" ] || [ ! -f "$SAMPLE" ]; then
  SAMPLE="$OUT/synthetic.hdf5"
  .venv/bin/python -m actsync_ros.eval.make_synthetic "$SAMPLE"
fi
step() { printf '\n\033[1m$ %s\033[0m\n' "$*"; "$@"; }
step $ACTSYNC audit "$SAMPLE"
step $ACTSYNC corrupt "$SAMPLE" "$OUT/shifted.hdf5" --shift 4
step $ACTSYNC audit "$OUT/shifted.hdf5"
step $ACTSYNC repair "$OUT/shifted.hdf5" "$OUT/repaired.hdf5"
step $ACTSYNC audit "$OUT/repaired.hdf5"
printf '\nFiles are in %s/.\n' "$OUT"
