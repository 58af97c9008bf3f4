#!/usr/bin/env bash
# The main job on built-in defaults: train the operator policy with the
# project's operator recipe (policies/operator-recipe.toml: SAC 64-64, the
# replay buffer seeded with planner demonstrations and a behaviour-cloning
# term on them; policies/default.toml: the `operator` observation, the
# log-utility reward, long-term (cumulative) fairness and ArduCopter motion)
# for 600 episodes (about 5 minutes here, plus the first build), then
# evaluate, through the policy kernel on the same 100 seeds, the freshly
# trained policy beside the shipped one (policies/default.bin: the same
# recipe and seed, so the fresh policy-best.bin is that file byte for
# byte), the `planner` and the `tour`: every operator measure
# (cumulative and per-slot f1, total data, final Jain, the worst-served
# BLS, energy, border slots).
# The run directory is runs/main (metrics.csv, eval.csv, checkpoint.bin,
# policy.bin, policy-best.bin). EPISODES=N changes the length, SEED=N the
# seed (1); other arguments are passed on to `aerocharge train`.
# The paper's own setting is `aerocharge train --algo sac-ppv --out DIR`;
# the paper-metric recipe is policies/recipe.toml (policies/README.md).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
cargo build --release --bin aerocharge
rm -rf runs/main
./target/release/aerocharge train --config policies/operator-recipe.toml \
    --scenario policies/default.toml \
    --episodes "${EPISODES:-600}" --seed "${SEED:-1}" --out runs/main "$@"
echo "== 100 evaluation episodes under copter motion, cumulative fairness: fresh (best evaluation), shipped, planner, tour"
./target/release/aerocharge evaluate --scenario policies/default.toml --episodes 100 \
    --policy runs/main/policy-best.bin policies/default.bin planner tour
