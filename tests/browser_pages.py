"""The 3D viewer's page checks, shared by its own browser test and the JupyterLab one: the canvas
draws, an orbit drag changes it, Play advances at the motion's fps (screenshots: out/browser/)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

SHOTS = Path(__file__).resolve().parents[1] / "out" / "browser"

PAGE = """<!doctype html><html><body style="margin:0"><div id="w"></div><script type="module">
import widget from './viewer3d.js';
const state = await (await fetch('state.json')).json();
const handlers = {};
const model = {get: k => state[k], set: (k, v) => { state[k] = v; }, save_changes() {},
  on(ev, f) { (handlers[ev] ??= []).push(f); }, off() {}, send() {}};
window.__state = state;
widget.render({model, el: document.getElementById('w')});
window.__ready = true;
</script></body></html>"""

# frames the viewer advances in one second of the page's own clock, from frame 0
RATE = """async () => {
  const box = document.querySelector('.sm-viewer3d-box');
  document.querySelector('.sm-viewer3d-play').click();
  const t0 = performance.now(), f0 = Number(box.dataset.frame);
  await new Promise(r => setTimeout(r, 1000));
  const f1 = Number(box.dataset.frame), t1 = performance.now();
  document.querySelector('.sm-viewer3d-play').click();
  return (f1 - f0) / ((t1 - t0) / 1000);
}"""


def canvas_pixels(page, path: Path) -> np.ndarray:
    import imageio.v3 as iio
    page.locator(".sm-viewer3d-canvas canvas").screenshot(path=str(path))
    return iio.imread(path)[..., :3].astype(np.int16)


def check_viewer_page(page, stem: str) -> dict:
    """The canvas draws (many colours, not one fill), an orbit drag changes the picture, Play
    advances frames at the motion's fps: the figures, with screenshots under out/browser/."""
    SHOTS.mkdir(parents=True, exist_ok=True)
    canvas = page.locator(".sm-viewer3d-canvas canvas")
    canvas.wait_for(timeout=60_000)
    a = canvas_pixels(page, SHOTS / f"{stem}_start.png")
    box = canvas.bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x + 160, y + 40, steps=12)
    page.mouse.up()
    b = canvas_pixels(page, SHOTS / f"{stem}_orbited.png")
    rate = page.evaluate(RATE)
    return {"colours": len(np.unique(a.reshape(-1, 3), axis=0)), "changed": float((np.abs(a - b).sum(-1) > 30).mean()),
            "rate": rate, "readout": page.locator(".sm-viewer3d-readout").inner_text()}
