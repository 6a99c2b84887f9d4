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

from browser_pages import SHOTS, check_viewer_page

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
        stop(proc, log)


def stop(proc, log) -> None:
    """Stop a server of ours by its PID (killed if it does not go in 20 s), its log closed."""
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
            # the editor fits 1000 px and no button's text is cut off
            editor = page.locator(".widget-vbox", has=page.locator("button[title=Move]")).last
            assert editor.evaluate("e => e.getBoundingClientRect().width") <= 1000
            cut = editor.locator("button").evaluate_all(
                "bs => bs.filter(b => b.scrollWidth > b.clientWidth + 1).map(b => b.textContent)")
            assert cut == [], cut
            # the 3D viewer (anywidget in JupyterLab): draws, orbits and plays in the page
            page.locator(".sm-viewer3d-canvas canvas").first.scroll_into_view_if_needed(timeout=120_000)
            got = check_viewer_page(page, "jupyterlab_viewer3d")
            assert got["colours"] > 50 and got["changed"] > 0.05 and got["rate"] >= 25.0, got
            # Synthesize: the bar moves with the solve, the old result hidden, the new one shown
            assert page.locator(".sm-viewer3d").count() == 1
            page.locator("button", has_text="Synthesize").first.click()
            bars, hidden = set(), False
            end = time.monotonic() + 240
            while page.locator(".sm-viewer3d").count() < 2 and time.monotonic() < end:
                width = page.locator(".widget-hprogress .progress-bar").first.evaluate("e => e.style.width")
                bars.add(width)
                hidden = hidden or page.get_by_text("the previous result is hidden").count() > 0
                time.sleep(0.1)
            assert page.locator(".sm-viewer3d").count() == 2, "no result after 240 s"
            moving = sorted(float(w.rstrip("%")) for w in bars if w.endswith("%") and 0 < float(w.rstrip("%")) < 100)
            assert hidden and len(moving) >= 2, bars
            page.get_by_text("keys not met").wait_for(timeout=30_000)
            assert page.get_by_text("the previous result is hidden").count() == 0
            page.screenshot(path=str(SHOTS / "jupyterlab_sketcher_result.png"), full_page=True)
        except Exception:
            page.screenshot(path=str(tmp / "failure.png"))
            print(f"screenshot: {tmp / 'failure.png'}; server log: {tmp / 'lab.log'}")
            raise
        finally:
            browser.close()


APP = Path(__file__).resolve().parents[1] / "apps" / "sketcher.ipynb"


def test_the_app_mode_shows_the_sketcher_in_voila(tmp_path):
    """``make app``'s page: Voila runs apps/sketcher.ipynb and shows one sketcher, no code."""
    pytest.importorskip("voila", reason="voila is not installed (test extras)")
    shutil.copy(APP, tmp_path / "sketcher.ipynb")            # its pose store is made beside it
    port = free_port()
    env = {**os.environ, "JUPYTER_RUNTIME_DIR": str(tmp_path / "runtime"), "JUPYTER_CONFIG_DIR": str(tmp_path / "config")}
    log = open(tmp_path / "voila.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "voila", "sketcher.ipynb", "--no-browser", f"--port={port}",
                             "--Voila.ip=127.0.0.1"], stdout=log, stderr=subprocess.STDOUT, env=env, cwd=tmp_path)
    base = f"http://127.0.0.1:{port}"
    try:
        wait_for("the Voila server", lambda: urllib.request.urlopen(base, timeout=5).status == 200, 90, proc)
        with playwright_api.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
            page = browser.new_page(viewport={"width": 1100, "height": 1000})
            try:
                start = time.monotonic()
                page.goto(base, timeout=180_000)
                page.locator("button", has_text="Key this value").wait_for(timeout=180_000)
                print(f"Voila showed the sketcher {time.monotonic() - start:.1f} s after the page was asked for")
                assert page.locator("button", has_text="Key this value").count() == 1      # one sketcher
                assert page.locator(".jupyter-widgets img").count() == 1                 # one picture of it
                text = page.locator("body").inner_text()
                assert "SketcherApp(" not in text and "import" not in text               # the code is hidden
                assert "sketchmotion" in text and "Key this value" in text
                cut = page.locator("button").evaluate_all(
                    "bs => bs.filter(b => b.scrollWidth > b.clientWidth + 1).map(b => b.textContent)")
                assert cut == [], cut                                               # no button's text cut off
                assert page.locator(".widget-dropdown select").nth(2).evaluate("e => e.value") != ""  # a stage chosen
                page.screenshot(path=str(SHOTS / "voila_app.png"), full_page=True)
            finally:
                browser.close()
    finally:
        stop(proc, log)
