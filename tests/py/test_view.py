"""The flight view in a real browser: Debian's headless Chromium driven by
its chromedriver over the W3C WebDriver protocol (plain HTTP and JSON, so no
client library is needed), against `aerocharge view` and a live
`sitl --view` flight.

Skipped, saying so, where chromium or chromedriver is missing
(scripts/test.sh has scripts/setup.sh install both). AEROCHARGE_SHOTS=DIR keeps the
screenshots (docs/img/ holds the committed ones).
"""

import base64
import json
import os
import pathlib
import shutil
import subprocess
import tempfile
import time
import urllib.error
import urllib.request

import pytest

from cli_helpers import aerocharge as cli, port as free_port

ROOT = pathlib.Path(__file__).resolve().parents[2]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")

pytestmark = pytest.mark.skipif(
    not (CHROMIUM and DRIVER),
    reason="the browser tests need Debian's chromium and chromium-driver (scripts/test.sh installs them)",
)


def wait_http(url: str, timeout: float = 30.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                return r.read()
        except (urllib.error.URLError, ConnectionError, OSError):
            time.sleep(0.1)
    raise TimeoutError(url)


class Browser:
    """One headless Chromium session through chromedriver."""

    def __init__(self):
        self.port = free_port()
        self.profile = tempfile.mkdtemp(prefix="aerocharge-chromium-")
        self.driver = subprocess.Popen(
            [DRIVER, f"--port={self.port}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        self.base = f"http://127.0.0.1:{self.port}"
        wait_http(self.base + "/status")
        caps = {
            "capabilities": {
                "alwaysMatch": {
                    "browserName": "chrome",
                    "goog:chromeOptions": {
                        "binary": CHROMIUM,
                        "args": [
                            "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                            "--no-first-run", "--disable-background-networking",
                            "--disable-component-update", "--disable-sync",
                            "--window-size=1100,1180", f"--user-data-dir={self.profile}",
                        ],
                    },
                    "goog:loggingPrefs": {"browser": "ALL"},
                }
            }
        }
        self.session = self.call("POST", "/session", caps)["sessionId"]

    def call(self, method, path, body=None):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.base + path, data=data, method=method,
                                     headers={"Content-Type": "application/json"})
        with urllib.request.urlopen(req, timeout=60) as r:
            return json.loads(r.read())["value"]

    def s(self, method, path, body=None):
        return self.call(method, f"/session/{self.session}{path}", body)

    def go(self, url):
        self.s("POST", "/url", {"url": url})

    def js(self, script, *args):
        return self.s("POST", "/execute/sync", {"script": script, "args": list(args)})

    def until(self, script, timeout=30.0, *args):
        t0 = time.time()
        while time.time() - t0 < timeout:
            v = self.js(script, *args)
            if v:
                return v
            time.sleep(0.1)
        raise TimeoutError(script)

    def console_errors(self):
        try:
            logs = self.s("POST", "/se/log", {"type": "browser"})
        except urllib.error.HTTPError:
            return []
        return [e for e in logs if e.get("level") == "SEVERE"]

    def screenshot(self, name):
        shots = os.environ.get("AEROCHARGE_SHOTS")
        if shots:
            png = base64.b64decode(self.s("GET", "/screenshot"))
            pathlib.Path(shots).mkdir(parents=True, exist_ok=True)
            (pathlib.Path(shots) / name).write_bytes(png)

    def close(self):
        try:
            self.s("DELETE", "")
        finally:
            self.driver.terminate()
            self.driver.wait(10)
            shutil.rmtree(self.profile, ignore_errors=True)


@pytest.fixture(scope="module")
def browser():
    b = Browser()
    yield b
    b.close()


def serve(*args):
    port = free_port()
    p = subprocess.Popen([str(cli()), "view", *map(str, args), "--listen", f"127.0.0.1:{port}"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    wait_http(f"http://127.0.0.1:{port}/api/flights")
    return p, f"http://127.0.0.1:{port}/"


# what the page shows of itself, read back from its DOM
STATE = """
const uav = document.querySelector('#map svg .uav');
const charts = {};
for (const p of document.querySelectorAll('#charts polyline.series'))
  charts[p.dataset.flight + ':' + p.dataset.key] = [p.dataset.last, +p.dataset.points];
return {
  slot: +document.getElementById('slot').textContent,
  total: +document.getElementById('total').textContent,
  status: document.getElementById('status').textContent,
  bls: document.querySelectorAll('#map svg .bls').length,
  uav: uav && [+uav.dataset.x, +uav.dataset.y, +uav.dataset.slot],
  targets: document.querySelectorAll('#map svg .target').length,
  charts: charts,
  map: document.getElementById('map').innerHTML,
};
"""

SCRUB = """
const s = document.getElementById('scrub');
s.value = arguments[0];
s.dispatchEvent(new Event('input'));
return true;
"""


def test_replay_of_a_committed_trace(browser, tmp_path):
    # the planner's episode 7 under the default scenario (ideal motion):
    # aerocharge evaluate --policy planner --episodes 1 --seed 7 --trace FILE
    trace = ROOT / "tests" / "py" / "data" / "planner-seed7.csv"
    p, url = serve(trace, "--seed", "7")
    try:
        browser.go(url)
        st = browser.until(f"const s = (() => {{ {STATE} }})(); return s.uav && s.uav[2] === 200 && s")
        assert st["bls"] == 20 and st["targets"] == 1 and st["status"] == "replay"
        # the scrubber to slot k puts the UAV at the trace's position of slot k
        rows = trace.read_text().splitlines()
        head = rows[0].split(",")
        for k in (1, 57, 143):
            browser.js(SCRUB, k)
            st = browser.until(f"const s = (() => {{ {STATE} }})(); return s.uav && s.uav[2] === {k} && s");
            row = dict(zip(head, rows[k].split(",")))
            assert st["slot"] == k
            assert abs(st["uav"][0] - float(row["x"])) < 1e-3 and abs(st["uav"][1] - float(row["y"])) < 1e-3
        browser.screenshot("view-replay.png")
        # the charts' last points: the episode's measures as `evaluate` gives them
        ev = tmp_path / "e.json"
        subprocess.run([str(cli()), "evaluate", "--policy", "planner", "--seed", "7",
                        "--episodes", "1", "--out", ev], check=True, capture_output=True)
        ep = json.loads(ev.read_text())["episodes"][0]
        ch = st["charts"]
        assert ch["0:data_bits"][1] == 200
        for key, metric in [("data_bits", "total_data_bits"), ("f1_per_slot", "f1_per_slot"),
                            ("f1_cumulative", "f1_cumulative"), ("energy_j", "f2"),
                            ("jain_cumulative", "final_jain"), ("border_slots", "border_slots")]:
            have, want = float(ch["0:" + key][0]), float(ep[metric])
            assert abs(have - want) <= 1e-3 * max(1.0, abs(want)), (key, have, want)
        assert browser.console_errors() == []
    finally:
        p.terminate()
        p.wait(10)


def test_two_policies_side_by_side(browser):
    p, url = serve("--policy", ROOT / "policies" / "default.bin", "planner",
                   "--scenario", ROOT / "policies" / "default.toml", "--seed", "7")
    try:
        browser.go(url)
        st = browser.until(f"const s = (() => {{ {STATE} }})(); return s.uav && s.uav[2] === 200 && s")
        assert st["bls"] == 40
        assert browser.js("return document.querySelectorAll('#map svg .share-diff').length") == 20
        assert set(k.split(":")[0] for k in st["charts"]) == {"0", "1"}
        browser.screenshot("view-side-by-side.png")
        assert browser.console_errors() == []
    finally:
        p.terminate()
        p.wait(10)


def test_a_live_flight_is_followed_and_ends_as_its_replay(browser, tmp_path):
    """A short sitl + bridge flight with `sitl --view`: the page's slot
    counter advances as the vehicle flies, and its final page equals the
    replay of the vehicle's report."""
    scenario = tmp_path / "short.toml"
    scenario.write_text((ROOT / "policies" / "default.toml").read_text() + "\nslots = 30\n")
    vport, mport = free_port(), free_port()
    report = tmp_path / "sitl.json"
    sitl = subprocess.Popen(
        [str(cli()), "sitl", "--listen", f"127.0.0.1:{mport}", "--flavour", "ardupilot",
         "--speedup", "5", "--ready-delay", "0", "--seed", "7", "--scenario", scenario,
         "--out", report, "--view", f"127.0.0.1:{vport}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_http(f"http://127.0.0.1:{vport}/api/flights")
        browser.go(f"http://127.0.0.1:{vport}/")
        browser.until("return document.getElementById('status').textContent === 'live'")
        bridge = subprocess.Popen(
            [str(cli()), "bridge", "--policy", ROOT / "policies" / "default.bin",
             "--scenario", scenario, "--connect", f"udpout:127.0.0.1:{mport}",
             "--autopilot", "ardupilot", "--time-scale", "5", "--seed", "7"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        seen = []
        t0 = time.time()
        while time.time() - t0 < 120:
            st = browser.js(f"return (() => {{ {STATE} }})()")
            if not seen or st["slot"] != seen[-1]:
                seen.append(st["slot"])
            if st["status"].startswith("live flight ended"):
                break
            time.sleep(0.2)
        assert bridge.wait(120) == 0
        sitl.wait(60)
        assert seen[-1] == 30, seen
        assert len([s for s in seen if 0 < s < 30]) >= 3, f"the counter did not advance: {seen}"
        live = browser.js(f"return (() => {{ {STATE} }})()")
        browser.screenshot("view-live.png")
        assert browser.console_errors() == []
    finally:
        sitl.terminate()
    p, url = serve(report, "--scenario", scenario)
    try:
        browser.go(url)
        replay = browser.until(f"const s = (() => {{ {STATE} }})(); return s.uav && s.uav[2] === 30 && s")
        assert replay["map"] == live["map"].replace("sitl  slot", f"{report.name}  slot")
        assert replay["charts"] == live["charts"]
    finally:
        p.terminate()
        p.wait(10)
