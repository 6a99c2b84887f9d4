"""Rendering produces real pictures: the character is visible, videos and plots are written."""
import imageio.v3 as iio
import numpy as np
import pytest

from sketchmotion import Motion, preset
from sketchmotion.render import plot_physics, render_motion, save_frames

def _body_mask(img):
    rgb = img.astype(float) / 255
    # the body material is blue: blue clearly above red and green
    return (rgb[..., 2] - rgb[..., 0] > 0.2) & (rgb[..., 2] - rgb[..., 1] > 0.08)


@pytest.fixture(scope="module")
def frames():
    ch = preset("adult-male")
    q = np.tile(ch.default_q(), (3, 1))
    q[1, ch.dof_index("l_shank:rx")] = 1.2      # bend a knee in the middle frame
    q[2, 0] += 0.5                              # step sideways in the last one
    return render_motion(Motion(ch, q, 30.0), width=320, height=240, progress=False)


def test_frame_shows_the_character(frames):
    assert frames.shape == (3, 240, 320, 3) and frames.dtype == np.uint8
    img = frames[0]
    mask = _body_mask(img)
    frac = mask.mean()
    assert 0.01 < frac < 0.5, frac                   # visible, not filling the picture
    ys, xs = np.nonzero(mask)
    assert ys.max() - ys.min() > 0.4 * img.shape[0]  # a standing figure: tall in the picture
    assert img.std() > 20                            # not a flat image
    # the three poses differ
    assert np.abs(frames[0].astype(int) - frames[1]).mean() > 0.2
    assert np.abs(frames[0].astype(int) - frames[2]).mean() > 0.2


def test_png_gif_mp4(frames, tmp_path):
    save_frames(frames[0], tmp_path / "a.png")
    np.testing.assert_array_equal(iio.imread(tmp_path / "a.png")[..., :3], frames[0])
    save_frames(frames, tmp_path / "a.gif", fps=10)
    assert iio.imread(tmp_path / "a.gif", index=None).shape[0] == 3
    assert not list(tmp_path.glob("*.partial*"))
    with pytest.raises(ValueError, match="unknown image/video format"):
        save_frames(frames, tmp_path / "a.avi")
    with pytest.raises(ValueError, match="does not exist"):
        save_frames(frames, tmp_path / "nowhere" / "a.mp4")


def test_a_failed_video_write_leaves_no_partial_file(frames, tmp_path, monkeypatch):
    import sketchmotion.render.video as video

    def broken(path, frames, fps):
        path.write_bytes(b"half a video")
        raise OSError("disk full")
    monkeypatch.setattr(video, "_write_mp4", broken)
    with pytest.raises(OSError, match="disk full"):
        save_frames(frames, tmp_path / "v.mp4")
    assert not any(tmp_path.iterdir())


def test_mp4_is_decodable(frames, tmp_path):
    import imageio_ffmpeg
    save_frames(frames, tmp_path / "v.mp4", fps=10)
    reader = imageio_ffmpeg.read_frames(str(tmp_path / "v.mp4"))
    meta = next(reader)
    assert tuple(meta["size"]) == (320, 240)
    n = sum(1 for _ in reader)
    assert n == 3


def test_physics_plot(tmp_path):
    t = np.linspace(0, 1, 31)[:, None]
    phys = {"com": np.hstack([t, 1 + 0 * t, t ** 2]), "com_velocity": np.zeros((31, 3)),
            "linear_momentum": np.hstack([t, -t, 0 * t]), "angular_momentum": np.hstack([0 * t, t, t])}
    p = plot_physics(phys, 30.0, tmp_path / "p.png", title="test", stages=[("ground", 0, 10), ("flight", 10, 20)])
    img = iio.imread(p)
    assert img.shape[0] > 400 and img.shape[1] > 600 and img[..., :3].std() > 10
    # flights whose COM does not fall at g are hatched over their band, in every panel
    from sketchmotion.render.plots import physics_figure
    fig = physics_figure(phys, 30.0, stages=[("ground", 0, 10), ("flight", 10, 20)], not_free=[(10, 20)])
    hatched = [[pt for pt in ax.patches if pt.get_hatch()] for ax in fig.axes]
    assert [len(h) for h in hatched] == [1, 1, 1]
    band = hatched[0][0]
    assert np.isclose(band.get_x(), 10 / 30) and np.isclose(band.get_x() + band.get_width(), 20 / 30)
    assert "flight, not falling at g" in fig.axes[0].get_legend_handles_labels()[1]


def test_stick_figures_choose_the_frames_that_matter_and_draw_the_pose():
    """key_frames: the crouch (lowest COM) and takeoff of a stage before a flight, the flight's
    peak, the landing and the lowest point after it; a stick figure's bones end at the joints
    forward kinematics puts them at."""
    import torch

    from sketchmotion.kinematics import forward_kinematics
    from sketchmotion.render.stick import bones, horizontal, key_frames, stick_figure, Panel, png
    y = np.ones(30)
    y[5], y[14], y[24] = 0.6, 1.5, 0.7
    stages = [("ground", 0, 9), ("flight", 10, 19), ("ground", 20, 29)]
    assert key_frames(stages, y) == [0, 5, 9, 14, 20, 24]
    assert len(key_frames(stages * 3, np.tile(y, 3), most=4)) == 4
    ch = preset("adult-male")
    q = ch.default_q()
    q[ch.dof_index("l_shank:rx")] = 1.0
    segs, sides = bones(ch, q)
    p = forward_kinematics(ch, torch.as_tensor(q[None])).p.numpy()[0]
    knee = ch.body_index("l_shank")
    assert any(np.allclose(s[1], p[knee]) for s in segs[0]) and sides.count("left") == sides.count("right")
    assert horizontal(np.array([0.0, 1.0, 2.0]), "z") == pytest.approx(2.0 * np.cos(np.radians(30)))
    assert png(stick_figure([Panel(ch, q, "bent knee")])).startswith(b"\x89PNG")


def _box_mask(img):
    rgb = img.astype(float) / 255       # the environment's grey-brown: red above blue, unlike floor and body
    return (rgb[..., 0] - rgb[..., 2] > 0.04) & (rgb[..., 0] > 0.2)


def test_raised_planes_and_bars_are_drawn():
    """A box under a plane's contacts and a rod along a bar, where the detection found them."""
    from sketchmotion.detect.environment import Bar, Environment, Plane
    from sketchmotion.render.scene import environment_meshes
    env = Environment(0.0, (Plane(0.3, (0.6, 0.3, 0.0), ()),),
                      (Bar((0.0, 2.2, 0.0), (1.0, 0.0, 0.0), 0, 5, ("l_hand", "r_hand"), ()),))
    box, rod = environment_meshes(env)
    np.testing.assert_allclose(box.bounds[:, 1], [0.0, 0.3], atol=1e-9)
    np.testing.assert_allclose(rod.bounds[:, 0], [-1.0, 1.0], atol=1e-6)      # 2 m along the bar's x
    np.testing.assert_allclose(rod.bounds[:, 1], [2.18, 2.22], atol=1e-3)
    ch = preset("adult-male")
    m = Motion(ch, np.tile(ch.default_q(), (1, 1)), 30.0)
    plain = render_motion(m, width=320, height=240, progress=False)[0]
    shown = render_motion(m, width=320, height=240, progress=False, environment=env)[0]
    assert _box_mask(shown).mean() > _box_mask(plain).mean() + 0.005
