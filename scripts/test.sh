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
# One build of everything the suite runs: every crate's tests, the CLI and
# the Python extension (python/, a cdylib that `cargo test` does not build).
# One cargo call over the whole workspace resolves features once, so the
# extension shares every crate the tests use; `maturin develop` (its own
# package selection, other features) rebuilt about 3 minutes of them on a
# fresh clone. PYO3_PYTHON: the interpreter pyo3's build script checks.
PYO3_PYTHON="$PWD/.venv/bin/python" cargo build --workspace --all-targets
cargo test --workspace "$@"
# The Python package (python/) from the tree, with the extension built above
# beside it (what `maturin develop` installs; `pip install ./python` builds a
# wheel instead), then its pytest suite against the CLI built above.
cp target/debug/lib_core.so python/aerocharge/_core.abi3.so
PYTHONPATH="$PWD/python" AEROCHARGE_BIN="$PWD/target/debug/aerocharge" \
    .venv/bin/python -m pytest -q python/tests
