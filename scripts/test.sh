#!/usr/bin/env bash
# The whole test suite: sets up what it needs, then runs every crate's tests.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
cargo test --workspace "$@"
