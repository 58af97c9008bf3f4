"""What the CLI's pytest files (test_*.py here) share: the CLI (`AEROCHARGE_BIN`, which
scripts/test.sh sets, or the debug build) and a free loopback port."""

import os
import pathlib
import socket

ROOT = pathlib.Path(__file__).resolve().parents[2]


def aerocharge() -> pathlib.Path:
    env = os.environ.get("AEROCHARGE_BIN")
    p = pathlib.Path(env) if env else ROOT / "target" / "debug" / "aerocharge"
    assert p.is_file(), f"{p}: build the CLI first (cargo build --bin aerocharge)"
    return p


def port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
