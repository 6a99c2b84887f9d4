"""End to end in a real browser: JupyterLab in headless Chromium (Playwright) runs a notebook
with the keyframe sketcher and the transition-pose editor, and clicks on their buttons travel to
the kernel and back (the status lines and key list the handlers write appear on the page). Needs Debian's chromium
(/usr/bin/chromium; .ci/run installs it), Playwright and JupyterLab (the test extras)."""
import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from browser_pages import check_viewer_page

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="no chromium at /usr/bin/chromium (Debian package chromium)"),
]
playwright_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (test extras)")
pytest.importorskip("jupyterlab", reason="jupyterlab is not installed (test extras)")

CELLS = ['from widgets import KeyframeSketcher\nsketcher = KeyframeSketcher("broad-jump")\nsketcher',
         'from widgets import TransitionPoseWidget\nposes = TransitionPoseWidget("broad-jump")\nposes',
         'from sketchmotion.examples import example_path\nfrom sketchmotion.motion import load_sketch\n'
         'from sketchmotion.synthesis import sketch_contacts\nfrom widgets import Viewer3D\n'
         'motion, found = sketch_contacts(load_sketch(example_path("broad-jump")))\n'
         'Viewer3D(motion, detection=found, stages=[(s.kind, s.first, s.last) for s in found.stages])']


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def get_json(url: str):
    with urllib.request.urlopen(url, timeout=5) as r:
        return json.loads(r.read())


def wait_for(what: str, test, timeout: float, proc=None):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the server exited ({proc.returncode}) while waiting for {what}")
        try:
            out = test()
            if out:
                return out
        except OSError:
            pass
        time.sleep(0.5)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


@pytest.fixture
def lab(tmp_path):
    """A JupyterLab server of our own on 127.0.0.1 (no token, no XSRF check, its settings,
    workspaces and runtime files under tmp_path, the news toast off), stopped by its PID."""
    root = tmp_path / "root"
    root.mkdir()
    nb = {"cells": [{"cell_type": "code", "execution_count": None, "metadata": {}, "outputs": [], "source": c}
                    for c in CELLS],
          "metadata": {"kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}},
          "nbformat": 4, "nbformat_minor": 5}
    (root / "sketch.ipynb").write_text(json.dumps(nb))
    app_settings = tmp_path / "app-settings"
    app_settings.mkdir()
    (app_settings / "overrides.json").write_text(json.dumps(
        {"@jupyterlab/apputils-extension:notification": {"fetchNews": "false", "checkForUpdates": False}}))
    port = free_port()
    env = {**os.environ, "JUPYTER_RUNTIME_DIR": str(tmp_path / "runtime"), "JUPYTER_CONFIG_DIR": str(tmp_path / "config")}
    cmd = [sys.executable, "-m", "jupyterlab", "--no-browser", "--ServerApp.ip=127.0.0.1", f"--ServerApp.port={port}",
           "--allow-root", "--IdentityProvider.token=", "--ServerApp.password=", "--ServerApp.disable_check_xsrf=True",
           f"--ServerApp.root_dir={root}", f"--LabApp.app_settings_dir={app_settings}",
           f"--LabApp.user_settings_dir={tmp_path / 'user-settings'}",
           f"--LabApp.workspaces_dir={tmp_path / 'workspaces'}"]
    log = open(tmp_path / "lab.log", "w")
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=root)
    base = f"http://127.0.0.1:{port}"
    try:
        wait_for("the JupyterLab server", lambda: get_json(f"{base}/api/status"), 90, proc)
        yield base, tmp_path
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()


def test_widgets_round_trip_clicks_in_jupyterlab(lab):
    base, tmp = lab
    with playwright_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)   # a fresh profile of its own
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        try:
            page.goto(f"{base}/lab/tree/sketch.ipynb", timeout=120_000)
            page.wait_for_selector(".jp-Notebook .jp-Cell", timeout=120_000)
            # the kernel started, idle, and the page connected to it, before the cell is run
            wait_for("an idle, connected kernel", lambda: [k for k in get_json(f"{base}/api/kernels")
                                                          if k["execution_state"] == "idle" and k["connections"] > 0], 120)
            page.click(".jp-Notebook .jp-Cell .jp-InputArea-editor")
            page.keyboard.press("Shift+Enter")                # runs the first cell, moves to the second
            page.keyboard.press("Shift+Enter")
            page.keyboard.press("Shift+Enter")                # the 3D viewer
            key = page.locator("button", has_text="Key this value")
            key.wait_for(timeout=180_000)
            img = page.locator(".jupyter-widgets img").first
            img.wait_for(timeout=60_000)
            assert img.evaluate("e => e.naturalWidth") > 100                   # the stick figure's PNG arrived
            assert "25" in page.locator(".widget-html", has_text="keys:").inner_text()
            # a click goes to the kernel, whose handler writes the status line back
            page.locator("button", has_text="Remove key").click()
            page.get_by_text("no pelvis:ty key at frame 0").wait_for(timeout=60_000)
            key.click()
            page.get_by_text("keyed pelvis:ty").wait_for(timeout=60_000)
            keys = page.locator(".widget-html", has_text="keys:").inner_text()
            assert keys.startswith("keys: 0:")                                     # the new key, first
            # the transition-pose editor: the prior's takeoff pose, re-posed by IK on a click
            move = page.locator("button[title=Move]")
            move.wait_for(timeout=180_000)
            assert "IK meets them to" in page.locator(".widget-html", has_text="targets from").inner_text()
            move.click()
            page.get_by_text("moved lower_body by [0, 0, 0] cm").wait_for(timeout=60_000)
            page.locator("button", has_text="Reset to suggestion").click()
            page.get_by_text("back to the suggestion").wait_for(timeout=60_000)
            # the 3D viewer (anywidget in JupyterLab): draws, orbits and plays in the page
            page.locator(".sm-viewer3d-canvas canvas").scroll_into_view_if_needed(timeout=120_000)
            got = check_viewer_page(page, "jupyterlab_viewer3d")
            assert got["colours"] > 50 and got["changed"] > 0.05 and got["rate"] >= 25.0, got
        except Exception:
            page.screenshot(path=str(tmp / "failure.png"))
            print(f"screenshot: {tmp / 'failure.png'}; server log: {tmp / 'lab.log'}")
            raise
        finally:
            browser.close()
