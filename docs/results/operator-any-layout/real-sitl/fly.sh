#!/bin/bash
# One flight of BLOB at episode seed SEED on a fresh real ArduCopter SITL
# (`../shared/ARDUPILOT-SITL.md`; ARDUPILOT: its checkout), speedup 10, the
# bridge at --time-scale 10, over this folder's scenario.toml. Writes
# OUT/NAME-SEED.json (the bridge's report), .csv (the per-slot log), .out.
# Run by hand, nothing else running:
#   for s in 7 8 9 10 11 12 13 14; do
#     ARDUPILOT=~/ardupilot ./fly.sh ../../../../policies/any-layout.bin any-layout $s OUT
#     ARDUPILOT=~/ardupilot ./fly.sh planner.bin planner $s OUT; done
#   python3 summary.py   # reads NAME-SEED.json here and evaluate.json
# The softened blob (policies/any-layout.bin since the evening of
# 2026-12-21) was flown as NAME softened, against the same planner flights:
#   python3 summary.py softened evaluate-softened.json
# The ensemble (policies/any-layout.bin since late on 2026-12-21) was flown
# as NAME ensemble, and the planner again as NAME planner2, the same evening:
#   python3 summary.py ensemble evaluate-ensemble.json [planner2]
set -u
BLOB=$(realpath "$1") NAME=$2 SEED=$3 OUT=$(realpath "$4")
AP=${ARDUPILOT:?set ARDUPILOT to the ArduPilot checkout}
HERE=$(cd "$(dirname "$0")" && pwd)
AEROCHARGE=${AEROCHARGE:-$HERE/../../../../target/release/aerocharge}
d=$(mktemp -d)
cd "$d"
"$AP/build/sitl/bin/arducopter" --model + --speedup 10 --defaults "$AP/Tools/autotest/default_params/copter.parm" \
  -I0 --serial0 tcp:0 --home -35.363261,149.165230,584,353 > sitl.log 2>&1 &
sp=$!
sleep 2
timeout 300 "$AEROCHARGE" bridge --policy "$BLOB" --connect tcpout:127.0.0.1:5760 \
  --autopilot ardupilot --time-scale 10 --scenario "$HERE/scenario.toml" --seed "$SEED" \
  --report "$OUT/$NAME-$SEED.json" --log "$OUT/$NAME-$SEED.csv" > "$OUT/$NAME-$SEED.out" 2>&1
echo "rc=$? $NAME $SEED"
kill $sp; wait $sp 2>/dev/null
cd /; rm -rf "$d"
