#!/usr/bin/env bash
# The main job on the bundled sample (25 scripted robosuite Lift demonstrations): audit the
# clean data, inject a +4 label shift, audit it, see the automatic repair refused (25 episodes
# is too few for an unattended rewrite), repair with an explicit, reviewed shift, re-audit.
# Every step is the command a user would type.
set -euo pipefail
cd "$(dirname "$0")/.."
ACTSYNC=.venv/bin/actsync
OUT=${OUT:-out/demo}
mkdir -p "$OUT"
SAMPLE=$(.venv/bin/python -c "from actsync_ros.data import sample_path; print(sample_path())")
step() { printf '\n\033[1m$ %s\033[0m\n' "$*"; "$@"; }
# outputs are never replaced without --overwrite: start from a clean slate
rm -f "$OUT/shifted.hdf5" "$OUT/repaired.hdf5"
step $ACTSYNC audit "$SAMPLE"
step $ACTSYNC corrupt "$SAMPLE" "$OUT/shifted.hdf5" --shift 4
step $ACTSYNC audit "$OUT/shifted.hdf5"
set +e
step $ACTSYNC repair "$OUT/shifted.hdf5" "$OUT/repaired.hdf5"
rc=$?
set -e
printf '(exit %d: refused, %s)\n' "$rc" "$( [ -e "$OUT/repaired.hdf5" ] && echo 'file written' || echo 'nothing written')"
step $ACTSYNC repair "$OUT/shifted.hdf5" "$OUT/repaired.hdf5" --shift -4 --force
step $ACTSYNC audit "$OUT/repaired.hdf5"
printf '\nFiles are in %s/. For a larger corpus the audit decides repair by itself:\n' "$OUT"
printf '  actsync generate --task Lift --demos 200 -o out/gen/lift200.hdf5  (about 5 minutes)\n'
printf '(generate needs the sim extra: `make test` installs every extra into .venv, or\n'
printf " .venv/bin/pip install -e '.[sim]')\n"
