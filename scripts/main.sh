#!/usr/bin/env bash
# The main job on built-in defaults: train a policy for docs/model.md's scenario
# with the project's recipe (policies/recipe.toml: SAC 64-64, the replay
# buffer seeded with tour demonstrations; policies/recipe-scenario.toml: the
# `ego` observation and the slot-ratio reward) for 600 episodes (about
# 2 minutes here, plus the first build), then evaluate, through the policy
# kernel on the same 100 seeds, the freshly trained policy beside the
# shipped pretrained one (policies/default.bin) and the `tour` baseline.
# The run directory is runs/main (metrics.csv, eval.csv, checkpoint.bin,
# policy.bin, policy-best.bin). EPISODES=N changes the length; other
# arguments are passed on to `aerocharge train` (e.g. --seed 3).
# The paper's own setting is `aerocharge train --algo sac-ppv --out DIR`.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
cargo build --release --bin aerocharge
rm -rf runs/main
./target/release/aerocharge train --config policies/recipe.toml \
    --scenario policies/recipe-scenario.toml \
    --episodes "${EPISODES:-600}" --out runs/main "$@"
echo "== 100 evaluation episodes: fresh (best evaluation), pretrained, planner, tour"
./target/release/aerocharge evaluate --scenario policies/default.toml --episodes 100 \
    --policy runs/main/policy-best.bin policies/default.bin planner tour
