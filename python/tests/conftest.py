"""Shared fixtures: the repository's paths and the `aerocharge` CLI that the
parity tests compare against (built by `cargo test`; `AEROCHARGE_BIN`
overrides it)."""

import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
DATA = pathlib.Path(__file__).resolve().parent / "data"


def _cli() -> pathlib.Path:
    env = os.environ.get("AEROCHARGE_BIN")
    if env:
        return pathlib.Path(env)
    for profile in ("debug", "release"):
        p = ROOT / "target" / profile / "aerocharge"
        if p.is_file():
            return p
    subprocess.run(
        ["cargo", "build", "--bin", "aerocharge"], cwd=ROOT, check=True, stdout=subprocess.DEVNULL
    )
    return ROOT / "target" / "debug" / "aerocharge"


@pytest.fixture(scope="session")
def cli() -> pathlib.Path:
    return _cli()


@pytest.fixture(scope="session")
def root() -> pathlib.Path:
    return ROOT


@pytest.fixture(scope="session")
def data() -> pathlib.Path:
    return DATA
