#!/usr/bin/env bash
# The main job on built-in defaults: train SAC-PPV on MODEL.md's scenario for
# 400 episodes (about 10 minutes here), then print its evaluation through the
# policy kernel beside the `tour` baseline on the same 20 seeds.
# The run directory is runs/sac-ppv (metrics.csv, eval.csv, checkpoint.bin,
# policy.bin). EPISODES=N changes the length; other arguments are passed on
# to `aerocharge train` (e.g. --seed 3, --algo sac).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
cargo build --release --bin aerocharge
rm -rf runs/sac-ppv
./target/release/aerocharge train --episodes "${EPISODES:-400}" --out runs/sac-ppv "$@"
