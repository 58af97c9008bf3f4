#!/usr/bin/env bash
# Installs what a new machine lacks for AeroCharge; idempotent and quiet when
# everything is already there. Sourced by scripts/main.sh, scripts/test.sh
# and .ci/run.
set -euo pipefail

if ! command -v cargo >/dev/null 2>&1; then
    echo "setup: cargo not found; install Rust with rustup first" >&2
    exit 1
fi

# The Cortex-M4F target: core must build for it (proof that it is no_std).
if command -v rustup >/dev/null 2>&1; then
    if ! rustup target list --installed | grep -qx thumbv7em-none-eabihf; then
        rustup target add thumbv7em-none-eabihf
    fi
fi
