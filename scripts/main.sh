#!/usr/bin/env bash
# The main job on built-in defaults: evaluate the `tour` baseline on MODEL.md's
# scenario for 100 episodes and write the result as JSON under runs/.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
mkdir -p runs
cargo run --release --bin aerocharge -- evaluate --policy tour --episodes 100 --out runs/tour.json "$@"
echo "wrote runs/tour.json"
