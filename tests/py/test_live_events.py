"""`bridge --view`: the live page's event stream, read with plain HTTP,
carries every slot the bridge closes, then `done`; its last slot ends on
the bridge's own score of the flight (`--report`'s `flown`)."""

import json
import pathlib
import subprocess
import time
import urllib.request

from cli_helpers import aerocharge as cli, port as free_port

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_bridge_view_streams_every_closed_slot(tmp_path):
    scenario = tmp_path / "short.toml"
    scenario.write_text((ROOT / "policies" / "default.toml").read_text() + "\nslots = 20\n")
    vport, mport = free_port(), free_port()
    sitl = subprocess.Popen(
        [str(cli()), "sitl", "--listen", f"127.0.0.1:{mport}", "--speedup", "5",
         "--ready-delay", "0", "--seed", "3", "--scenario", scenario],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    report = tmp_path / "bridge.json"
    log = tmp_path / "bridge.csv"
    bridge = subprocess.Popen(
        [str(cli()), "bridge", "--policy", ROOT / "policies" / "default.bin", "--scenario", scenario,
         "--connect", f"udpout:127.0.0.1:{mport}", "--autopilot", "ardupilot", "--time-scale", "5",
         "--seed", "3", "--report", report, "--log", log, "--view", f"127.0.0.1:{vport}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        t0 = time.time()
        while True:
            try:
                stream = urllib.request.urlopen(f"http://127.0.0.1:{vport}/api/events", timeout=120)
                break
            except OSError:
                assert time.time() - t0 < 30, "the bridge's view never answered"
                time.sleep(0.1)
        slots, done = [], False
        event = None
        for raw in stream:
            line = raw.decode().rstrip("\n")
            if line.startswith("event: "):
                event = line[7:]
            elif line.startswith("data: ") and event == "slot":
                d = json.loads(line[6:])
                assert d["index"] == len(slots) and 'class="uav"' in d["svg"]
                slots.append(d["slot"])
            elif line.startswith("data: ") and event == "done":
                done = True
                break
        assert bridge.wait(120) == 0
        assert done and len(slots) == 20, (done, len(slots))
        assert [s["t"] for s in slots] == list(range(1, 21))
        flown = json.loads(report.read_text())["flown"]
        assert abs(slots[-1]["data_bits"] - flown["total_data_bits"]) <= 1e-3 * flown["total_data_bits"]
        assert abs(slots[-1]["f1_cumulative"] - flown["f1_cumulative"]) <= 1e-3 * flown["f1_cumulative"]
        # the log replays to the same slots: the `close` row ends the last one
        rows = log.read_text().splitlines()
        assert sum(r.split(",")[1] == "close" for r in rows[1:]) == 1
    finally:
        bridge.kill()
        sitl.terminate()
        sitl.wait(30)
    out = subprocess.run([str(cli()), "view", log, "--scenario", scenario, "--seed", "3",
                          "--gif", tmp_path / "b.gif", "--gif-step", "10"],
                         capture_output=True, text=True, check=True)
    assert "20 slots" in out.stderr
    # the bridge's report: its slots scored the same way, the last one
    # (which the report does not close) left out
    out = subprocess.run([str(cli()), "view", report, "--scenario", scenario, "--seed", "3",
                          "--gif", tmp_path / "r.gif", "--gif-step", "10"],
                         capture_output=True, text=True, check=True)
    assert "19 slots" in out.stderr
