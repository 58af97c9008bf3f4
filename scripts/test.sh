#!/usr/bin/env bash
# The whole test suite: sets up what it needs, then runs every crate's tests.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
# proptest draws its cases from this seed, so that a run here and CI's run on a
# fresh clone test the same cases; export another value to explore new ones
# (cases that once failed replay from */proptest-regressions either way).
export PROPTEST_RNG_SEED="${PROPTEST_RNG_SEED:-1}"
# A one-node Slurm cluster (Debian's slurm-wlm and munge) for the grid's job
# array tests; where this cannot be root they run the array's tasks by bash
# and say so.
as_root=""
if [ "$(id -u)" -ne 0 ]; then
    as_root="sudo -n"
fi
if [ -z "$as_root" ] || (command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null); then
    rc=0
    $as_root bash scripts/slurm-local.sh start || rc=$?
    if [ "$rc" -eq 0 ]; then
        export AEROCHARGE_SLURM=required
    elif [ "$rc" -ne 3 ]; then
        exit "$rc"
    fi
else
    echo "test.sh: not root and no password-less sudo: the Slurm tests run without a cluster" >&2
fi
cargo test --workspace "$@"
# The Python package (python/): a dev build into .venv (the test profile is
# the dev profile: crates with the same features are shared with the build
# above; on a fresh clone the rest takes about 3 minutes), then its pytest
# suite against the CLI built above.
VIRTUAL_ENV="$PWD/.venv" .venv/bin/maturin develop -q -m python/Cargo.toml
AEROCHARGE_BIN="$PWD/target/debug/aerocharge" .venv/bin/python -m pytest -q python/tests
