"""The monitor page in a real browser (headless Chromium) during `ksyn run tasks/mount_bulb.yaml --monitor`."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = os.environ.get("KSYN_CHROMIUM", "/usr/bin/chromium")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]

# Records, in the page, each (node, status) as it first appears, with the number of updates applied so far.
OBSERVER = """
window.ksynSeen = [];
new MutationObserver((records) => {
  const n = window.ksynUpdates || 0;
  for (const r of records) {
    const targets = r.type === "attributes" ? [r.target] :
      [...r.addedNodes].flatMap((a) => a.querySelectorAll ? [...a.querySelectorAll("[data-node]")] : []);
    for (const t of targets) {
      if (t.dataset && t.dataset.node) window.ksynSeen.push([t.dataset.node, t.dataset.status, n]);
    }
  }
}).observe(document, {subtree: true, childList: true, attributes: true, attributeFilter: ["data-status"]});
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_http(url: str, proc: subprocess.Popen, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"ksyn run ended before the monitor answered: {proc.stderr.read()}")
        try:
            urllib.request.urlopen(url, timeout=1).close()
            return
        except OSError:
            time.sleep(0.1)
    raise AssertionError(f"the monitor at {url} did not answer within {timeout_s} s")


@pytest.mark.slow
def test_chromium_sees_the_tree_run_in_order_and_draws_the_page(tmp_path):
    if not (Path(CHROMIUM).is_file() or shutil.which(CHROMIUM)):
        pytest.skip(f"Chromium is absent ({CHROMIUM}; Debian package 'chromium', installed by .ci/run)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright (the [browser-tests] extra) is absent")
    port = _free_port()
    url = f"http://127.0.0.1:{port}/"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = None
    # The browser is up before the run starts: Chromium's start-up (seconds on a loaded machine) would
    # otherwise let the first skills end before the page is there to see them run.
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 900})
            page.add_init_script(OBSERVER)
            proc = subprocess.Popen([sys.executable, "-m", "ksyn_runtime", "run", "tasks/mount_bulb.yaml", "--monitor",
                                     f"127.0.0.1:{port}", "--log-dir", str(tmp_path), "--json", "--quiet"],
                                    cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            _wait_http(url + "api/state", proc, 300)
            page.goto(url)
            page.wait_for_selector('[data-node="mount bulb"][data-status="SUCCESS"]', timeout=180_000)
            seen = page.evaluate("window.ksynSeen")
            updates = page.evaluate("window.ksynUpdates")
            root_status = page.get_attribute('[data-node="mount bulb"]', "data-status")
            shot = tmp_path / "monitor.png"
            page.screenshot(path=str(shot), full_page=True)
            events = page.inner_text("#events")
            out, err = proc.communicate(timeout=120)
        finally:
            browser.close()
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
    assert proc.returncode == 0, err
    assert '"status": "SUCCESS"' in out.strip().splitlines()[-1]
    first: dict[tuple[str, str], int] = {}
    for node, status, n in seen:
        first.setdefault((node, status), n)

    def at(node: str, status: str) -> int:
        assert (node, status) in first, f"never saw {node!r} {status}; saw {sorted(first)}"
        return first[(node, status)]

    # Statuses change in the order of the tree: each skill ends before the next starts.
    assert at("find bulb", "SUCCESS") <= at("approach bulb", "RUNNING") < at("approach bulb", "SUCCESS")
    assert at("approach bulb", "SUCCESS") <= at("grasp bulb", "RUNNING") < at("grasp bulb", "SUCCESS")
    assert at("grasp bulb", "SUCCESS") <= at("carry", "RUNNING") < at("carry", "SUCCESS")
    assert at("carry", "SUCCESS") <= at("screw bulb in", "RUNNING") < at("screw bulb in", "SUCCESS")
    assert root_status == "SUCCESS" and updates > 20
    assert "+ grasp bulb: grasped" in events
    from PIL import Image

    pixels = np.asarray(Image.open(shot).convert("L"), float)
    assert pixels.shape[0] >= 900 and pixels.std() > 10.0          # not a blank page

    # The same page over the finished log: the slider goes back to the grasp.
    log = json.loads(out.strip().splitlines()[-1])["log"]
    port = _free_port()
    viewer = subprocess.Popen([sys.executable, "-m", "ksyn_runtime", "monitor", "--log", log, "--http",
                               f"127.0.0.1:{port}", "--for-s", "120"], cwd=ROOT, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
    try:
        assert viewer.stdout.readline().strip() == f"READY http://127.0.0.1:{port}/"
        with sync_api.sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
            try:
                page = browser.new_page()
                page.goto(f"http://127.0.0.1:{port}/")
                page.wait_for_selector("#timebar:not([hidden])")
                duration = float(page.get_attribute("#slider", "max"))
                statuses = {}
                for t in (0.0, duration):
                    page.evaluate("(t) => { const s = document.getElementById('slider'); s.value = String(t); "
                                  "s.dispatchEvent(new Event('input')); }", t)
                    page.wait_for_function("(t) => Math.abs(Number(document.getElementById('t-label')"
                                           ".textContent) - t) < 0.05", arg=t)
                    page.wait_for_timeout(300)
                    statuses[t] = page.get_attribute('[data-node="screw bulb in"]', "data-status")
            finally:
                browser.close()
    finally:
        viewer.terminate()
        viewer.wait(timeout=20)
    assert duration > 5.0 and statuses == {0.0: "INVALID", duration: "SUCCESS"}


# In the page: connect to Foxglove's WebSocket server as the Foxglove app does, subscribe to a few
# channels, and count the messages of each for a while.
FOXGLOVE_CLIENT = """async ([port, wanted, seconds]) => {
  const ws = new WebSocket("ws://127.0.0.1:" + port, ["foxglove.sdk.v1", "foxglove.websocket.v1"]);
  ws.binaryType = "arraybuffer";
  const topics = {}, bySub = {}, counts = {};
  let server = null, next = 1;
  ws.onmessage = (ev) => {
    if (typeof ev.data === "string") {
      const m = JSON.parse(ev.data);
      if (m.op === "serverInfo") server = m.name;
      if (m.op === "advertise") for (const c of m.channels) {
        topics[c.id] = [c.topic, c.schemaName];
        if (wanted.includes(c.topic)) {
          bySub[next] = c.topic;
          ws.send(JSON.stringify({op: "subscribe", subscriptions: [{id: next++, channelId: c.id}]}));
        }
      }
    } else {
      const v = new DataView(ev.data);
      if (v.getUint8(0) === 1) { const t = bySub[v.getUint32(1, true)]; counts[t] = (counts[t] || 0) + 1; }
    }
  };
  await new Promise((resolve) => setTimeout(resolve, seconds * 1000));
  ws.close();
  return {server, topics: Object.values(topics), counts};
}"""


@pytest.mark.slow
def test_the_foxglove_live_view_streams_the_logs_channels(tmp_path):
    """`ksyn run --live`: a WebSocket client sees the log's channels, live samples and the once-only calibration."""
    if not (Path(CHROMIUM).is_file() or shutil.which(CHROMIUM)):
        pytest.skip(f"Chromium is absent ({CHROMIUM}; Debian package 'chromium', installed by .ci/run)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright (the [browser-tests] extra) is absent")
    from ksyn_runtime.recording import summarize

    live, http = _free_port(), _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "ksyn_runtime", "run", "tasks/mount_bulb.yaml", "--live",
                             "--live-port", str(live), "--monitor", f"127.0.0.1:{http}", "--log-dir", str(tmp_path),
                             "--json", "--quiet"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wanted = ["/ksyn/sim/hand/state", "/ksyn/sim/tree", "/sim/camera/calibration"]
    try:
        _wait_http(f"http://127.0.0.1:{http}/api/state", proc, 300)
        with sync_api.sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
            try:
                page = browser.new_page()
                page.goto(f"http://127.0.0.1:{http}/")     # a loopback page may open a loopback WebSocket
                page.wait_for_selector('[data-node="approach bulb"]', timeout=180_000)
                got = page.evaluate(FOXGLOVE_CLIENT, [live, wanted, 3])
            finally:
                browser.close()
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    log = json.loads(out.strip().splitlines()[-1])["log"]
    channels = {c["topic"]: c["schema"] for c in summarize(log)["channels"]}
    assert got["server"] == "ksyn"
    advertised = {t: s for t, s in got["topics"]}
    assert set(wanted) <= set(advertised) and all(channels[t] == s for t, s in advertised.items())
    assert got["counts"].get("/ksyn/sim/hand/state", 0) > 10 and got["counts"].get("/ksyn/sim/tree", 0) > 10
    assert got["counts"].get("/sim/camera/calibration", 0) >= 1, err   # written once, before this client came
    counts = {c["topic"]: c["count"] for c in summarize(log)["channels"]}
    assert counts["/sim/camera/calibration"] == 1 and counts["/robot_description"] == 1   # re-sent live only
