#!/usr/bin/env bash
# Installs what a new machine lacks for AeroCharge; idempotent and quiet when
# everything is already there. Sourced by scripts/main.sh, scripts/test.sh
# and .ci/run.
set -euo pipefail

if ! command -v cargo >/dev/null 2>&1; then
    echo "setup: cargo not found; install Rust with rustup first" >&2
    exit 1
fi

# The Cortex-M4F target: core and firmware-sim must build for it, and the
# QEMU test cross-compiles the firmware image.
if command -v rustup >/dev/null 2>&1; then
    if ! rustup target list --installed | grep -qx thumbv7em-none-eabihf; then
        rustup target add thumbv7em-none-eabihf
    fi
fi

# Debian's packages: QEMU for the cross-compiled inference tests
# (qemu-system-arm), and, for the test suite only (scripts/test.sh sets
# AEROCHARGE_SETUP_BROWSER=1), Chromium with its driver for the flight
# view's browser tests (tests/py/test_view.py).
apt_missing=""
command -v qemu-system-arm >/dev/null 2>&1 || apt_missing="$apt_missing qemu-system-arm"
if [ "${AEROCHARGE_SETUP_BROWSER:-0}" = 1 ]; then
    command -v chromium >/dev/null 2>&1 || apt_missing="$apt_missing chromium"
    command -v chromedriver >/dev/null 2>&1 || apt_missing="$apt_missing chromium-driver"
fi
if [ -n "$apt_missing" ]; then
    sudo=""
    if [ "$(id -u)" -ne 0 ]; then
        sudo="sudo"
    fi
    export DEBIAN_FRONTEND=noninteractive
    $sudo apt-get update -qq
    # shellcheck disable=SC2086
    $sudo apt-get install -y -qq $apt_missing >/dev/null
fi

# pymavlink, MAVLink's reference implementation, in a virtual environment of
# the repository's own (.venv) for the interoperability tests.
if ! .venv/bin/python -c "import pymavlink" >/dev/null 2>&1; then
    python3 -m venv .venv
    .venv/bin/pip install -q pymavlink==2.4.50
fi

# The Python package's build and test tools (python/: maturin builds the
# extension; its tests run Gymnasium's checker under pytest).
if ! .venv/bin/python -c "import gymnasium, numpy, pytest, maturin" >/dev/null 2>&1; then
    .venv/bin/pip install -q maturin==1.16.0 numpy==2.2.6 gymnasium==1.2.2 pytest==8.4.2
fi

# TensorBoard, whose own reader (its event accumulator) the suite reads the
# runs' event files with (tests/py/test_tensorboard.py), and which shows
# them: `.venv/bin/tensorboard --logdir runs/`.
if ! .venv/bin/python -c "import tensorboard" >/dev/null 2>&1; then
    .venv/bin/pip install -q tensorboard==2.22.0
fi
