#!/usr/bin/env bash
# The whole test suite: sets up what it needs, then runs every crate's tests.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
# proptest draws its cases from this seed, so that a run here and CI's run on a
# fresh clone test the same cases; export another value to explore new ones
# (cases that once failed replay from */proptest-regressions either way).
export PROPTEST_RNG_SEED="${PROPTEST_RNG_SEED:-1}"
cargo test --workspace "$@"
