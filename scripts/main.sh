#!/usr/bin/env bash
# The main job on built-in defaults: train the operator policy with the
# project's operator recipe, evolution strategies on a residual correction
# of the planner (`aerocharge es`, docs/learning.md "Residual on the
# planner": a 90-16-3 network whose output u moves the planner's action b
# to clip(b + 0.3 u); 32 candidates per iteration, each scored on the
# cumulative f1 of 16 whole training episodes), on policies/default.toml
# (the `operator` observation, long-term (cumulative) fairness, ArduCopter
# motion), for 310 iterations (about 3-4 minutes on two cores here, plus
# the first build). Every 10 iterations the centre is validated on 50
# episodes of its own seeds; policy-best.bin is the best one whose final
# Jain is at least the planner's there and that never touched the border:
# the shipped policies/default.bin, byte for byte (checked below). Then
# evaluate, through the policy kernel on the same 100 evaluation seeds, the
# fresh policy beside the shipped one, the `planner` and the `tour`: every
# operator measure (cumulative and per-slot f1, total data, final Jain, the
# worst-served BLS, energy, border slots).
# The run directory is runs/main (config.toml, es.csv, validation.csv,
# checkpoint.bin, policy.bin, policy-best.bin). ITERATIONS=N changes the
# length, SEED=N the seed (229); other arguments are passed on to
# `aerocharge es`.
# The SAC operator recipe is `aerocharge train --config
# policies/operator-recipe.toml --scenario policies/default.toml --out DIR`;
# the paper's own setting is `aerocharge train --algo sac-ppv --out DIR`
# (policies/README.md).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
cargo build --release --bin aerocharge
rm -rf runs/main
./target/release/aerocharge es --scenario policies/default.toml \
    --iterations "${ITERATIONS:-310}" --seed "${SEED:-229}" --out runs/main "$@"
if cmp -s runs/main/policy-best.bin policies/default.bin; then
    echo "runs/main/policy-best.bin is policies/default.bin, byte for byte"
else
    echo "runs/main/policy-best.bin differs from policies/default.bin (other settings, or another build)"
fi
echo "== 100 evaluation episodes under copter motion, cumulative fairness: fresh (best validated), shipped, planner, tour"
./target/release/aerocharge evaluate --scenario policies/default.toml --episodes 100 \
    --policy runs/main/policy-best.bin policies/default.bin planner tour
