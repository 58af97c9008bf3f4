#!/usr/bin/env bash
# The whole test suite: sets up what it needs, then runs every crate's tests.
set -euo pipefail
cd "$(dirname "$0")/.."
# the browser tests' Chromium too (tests/py/test_view.py)
export AEROCHARGE_SETUP_BROWSER=1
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
cross_pid=""
trap 'if [ -n "$cross_pid" ]; then kill "$cross_pid" 2>/dev/null || true; fi' EXIT
if [ "$#" -gt 0 ]; then
    # a test filter or cargo options: the plain run
    cargo test --workspace "$@"
else
    # The cross-crate tests (tests/: the SITL flights, which fly on the
    # clock at 10x and take turns, QEMU, pymavlink) spend most of their
    # 4-5 minutes waiting, not computing: they run beside the CPU-bound
    # rest instead of after it. The test executables come from the one
    # build above and run as `cargo test` runs them, each in its crate's
    # folder; a cargo call per crate would resolve features per crate and
    # build mavlink, gemm and their dependants again.
    json="$(mktemp)"
    cargo test --workspace --no-run --message-format=json >"$json"
    run_each() {
        while IFS=$'\t' read -r dir exe name; do
            echo "     Running $name (${exe#"$PWD"/})"
            # stdin stays the list: a test (QEMU, a child process) must not read it
            (cd "$dir" && "$exe" </dev/null)
        done
    }
    cross_log="$(mktemp)"
    .venv/bin/python scripts/test-executables.py --in tests <"$json" | run_each >"$cross_log" 2>&1 &
    cross_pid=$!
    .venv/bin/python scripts/test-executables.py --not-in tests <"$json" | run_each
    rm -f "$json"
    cargo test --workspace --doc
fi
# The Python package (python/) from the tree, with the extension built above
# beside it (what `maturin develop` installs; `pip install ./python` builds a
# wheel instead), then its pytest suite against the CLI built above, and the
# CLI's own pytest files (tests/py: TensorBoard's reader on the event files,
# the flight view in headless Chromium).
cp target/debug/lib_core.so python/aerocharge/_core.abi3.so
PYTHONPATH="$PWD/python" AEROCHARGE_BIN="$PWD/target/debug/aerocharge" \
    .venv/bin/python -m pytest -q python/tests tests/py
if [ -n "$cross_pid" ]; then
    cross_rc=0
    wait "$cross_pid" || cross_rc=$?
    cross_pid=""
    echo "== the cross-crate tests (tests/, run beside the above)"
    cat "$cross_log"
    rm -f "$cross_log"
    if [ "$cross_rc" -ne 0 ]; then
        echo "test.sh: the cross-crate tests failed (exit $cross_rc)" >&2
        exit "$cross_rc"
    fi
fi
