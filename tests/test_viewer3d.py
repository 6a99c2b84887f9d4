"""The 3D viewer: the frames it sends re-read as rigid bodies (the COM they imply, the contact
markers standing still, the environment the detection found), its refusals, and its front end
in headless Chromium (Debian's package, driven by Playwright): the canvas draws, orbiting
changes the picture, playback runs at the motion's fps in the browser. Screenshots go to
out/browser/."""
from __future__ import annotations

import functools
import http.server
import json
import shutil
import threading
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

pytest.importorskip("anywidget", reason="anywidget is not installed (test extras)")

from sketchmotion.character.presets import preset  # noqa: E402
from sketchmotion.kinematics.chunked import com_path  # noqa: E402
from sketchmotion.motion import Motion, load_sketch  # noqa: E402
from sketchmotion.synthesis import sketch_contacts  # noqa: E402
from browser_pages import PAGE, check_viewer_page  # noqa: E402
from widgets import viewer3d  # noqa: E402
from widgets.viewer3d import SPACING, Viewer3D, ViewerBundleMissing  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[1] / "sketchmotion" / "examples"
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
needs_bundle = pytest.mark.skipif(not viewer3d.BUNDLE.exists(), reason="the viewer's JavaScript is not built (make js)")


def sketch(name):
    return load_sketch(EXAMPLES / f"{name}.json")


def frames_of(data, n_bodies):
    f = np.asarray(data["frames"]).reshape(-1, n_bodies, 7)
    return f[..., :3], Rotation.from_quat(f[..., 3:].reshape(-1, 4)).as_matrix().reshape(*f.shape[:2], 3, 3)


@needs_bundle
def test_the_frames_sent_imply_the_motions_com_and_still_contacts():
    sk = sketch("broad-jump")
    motion, det = sketch_contacts(sk)
    v = Viewer3D(motion, detection=det, stages=[(s.kind, s.first, s.last) for s in det.stages])
    ch = motion.character
    (data,) = v.motions
    p, R = frames_of(data, ch.n_bodies)
    assert p.shape[0] == motion.n_frames
    # the bodies as the browser places them: their mass-weighted COMs are the motion's COM
    c = (np.einsum("tbij,bj->tbi", R, ch.coms) + p)
    C = np.einsum("b,tbi->ti", ch.masses, c) / ch.masses.sum()
    ref = com_path(ch, motion.q)
    assert np.abs(C - ref).max() < 1e-4 and np.abs(np.reshape(data["com"], (-1, 3)) - ref).max() < 1e-5
    v_ref = np.gradient(ref, 1 / motion.fps, axis=0)
    assert np.abs(np.reshape(data["velocity"], (-1, 3)) - v_ref).max() < 1e-3
    # a positional contact's marker stays where the detection put it, on the floor
    pos = [c for c in data["contacts"] if c["category"] == "positional"]
    assert pos and len(pos) == sum(c.category == "positional" for c in det.contacts)
    for c in pos:
        pts = np.reshape(c["points"], (-1, 3))
        assert len(pts) == c["last"] - c["first"] + 1
        assert np.abs(pts - pts[0]).max() < 5e-3 and abs(pts[:, 1].min()) < 0.03
    assert v.stages[0][0] == "ground" and v.environment["floor"] == 0.0 and not v.environment["bars"]


@needs_bundle
def test_the_environment_shows_raised_planes_and_bars():
    motion, det = sketch_contacts(sketch("handspring"))
    env = Viewer3D(motion, detection=det).environment
    heights = [p["height"] for p in env["planes"]]
    assert heights and max(heights) >= 0.15                     # the box under the hands
    motion, det = sketch_contacts(sketch("high-bar"))
    env = Viewer3D(motion, detection=det).environment
    (bar,) = env["bars"]
    assert bar["point"][1] > 2.0 and abs(np.linalg.norm(bar["direction"]) - 1) < 1e-9


@needs_bundle
def test_side_by_side_and_overlay_layouts():
    sk = sketch("broad-jump")
    m = sk.interpolate()
    side = Viewer3D(m, m, labels=["a", "b"], layout="side")
    offsets = np.array([d["offset"] for d in side.motions])
    assert np.allclose(offsets.sum(0), 0) and np.isclose(np.linalg.norm(offsets[1] - offsets[0]), SPACING)
    travel = "x" if np.ptp(m.q[:, 0]) > np.ptp(m.q[:, 2]) else "z"
    assert offsets[1]["xz".index(travel) * 2] == 0                       # across the travel, not along it
    over = Viewer3D(m, m, labels=["sketch", "result"], layout="overlay")
    assert [d["opacity"] for d in over.motions] == [0.35, 1.0] and not np.any([d["offset"] for d in over.motions])
    assert [b["name"] for b in over.bodies] == list(m.character.body_names)


@needs_bundle
def test_bad_input_is_refused_with_what_to_do(monkeypatch):
    m = sketch("broad-jump").interpolate()
    with pytest.raises(ValueError, match="at least one motion"):
        Viewer3D()
    with pytest.raises(TypeError, match="Motion objects"):
        Viewer3D(m.q)
    with pytest.raises(ValueError, match="layout must be one of"):
        Viewer3D(m, layout="stacked")
    with pytest.raises(ValueError, match="2 motions but 1 labels"):
        Viewer3D(m, m, labels=["x"])
    child = preset("child")
    with pytest.raises(ValueError, match="one character"):
        Viewer3D(m, Motion(child, np.tile(child.default_q(), (3, 1)), m.fps))
    with pytest.raises(ValueError, match="pixels"):
        Viewer3D(m, width=50)
    monkeypatch.setattr(viewer3d, "BUNDLE", Path("/nonexistent/viewer3d.js"))
    with pytest.raises(ViewerBundleMissing, match="make js"):
        Viewer3D(m)


class Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


@pytest.mark.slow
@needs_bundle
@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="no chromium at /usr/bin/chromium (Debian package chromium)")
def test_the_front_end_draws_orbits_and_plays_in_chromium(tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (test extras)")
    motion, det = sketch_contacts(sketch("broad-jump"))
    v = Viewer3D(motion, detection=det, stages=[(s.kind, s.first, s.last) for s in det.stages], momentum=True)
    state = {k: getattr(v, k) for k in ("bodies", "motions", "environment", "stages", "fps", "frame", "playing",
                                        "center", "extent", "width", "height", "show_com", "show_path",
                                        "show_contacts", "show_momentum")}
    (tmp_path / "state.json").write_text(json.dumps(state))
    shutil.copy(viewer3d.BUNDLE, tmp_path / "viewer3d.js")
    (tmp_path / "index.html").write_text(PAGE)
    handler = functools.partial(Quiet, directory=str(tmp_path))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        with sync_api.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=["--headless", "--no-sandbox"])
            page = browser.new_page(viewport={"width": 900, "height": 700})
            errors = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(f"http://127.0.0.1:{server.server_address[1]}/index.html")
            page.wait_for_function("window.__ready === true", timeout=30_000)
            assert page.locator(".sm-viewer3d-readout").inner_text().startswith("frame 0 / 59 · t = 0.00 s · ground")
            got = check_viewer_page(page, "viewer3d")
            browser.close()
    finally:
        server.shutdown()
    assert not errors, errors
    assert got["colours"] > 50, got                   # shaded bodies, floor, grid: not a blank fill
    assert got["changed"] > 0.05, got                 # the orbit moved the camera
    assert got["rate"] >= 25.0, got                   # 30 fps motion, played in the page
