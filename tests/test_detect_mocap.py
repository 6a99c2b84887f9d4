"""Detection on real motion capture: flight stages against an independent marker reference."""
import json

import pytest

from conftest import MOCAP, mocap_params, needs_mocap
from flight_reference import com_vertical_acceleration, count_runs, f1_score, reference_flight, with_jitter
from sketchmotion.cli import main
from sketchmotion.detect import detect
from sketchmotion.detect.fall import not_falling_freely
from sketchmotion.io.bvh import load_bvh

# clips whose flight stages the detector must reproduce (F1 of 'in flight' frames); the small
# jetes with pirouettes, the cartwheel and the jogging clip are reported by
# benchmarks/detection_bench.py
F1_AT_LEAST = {
    "cmu_01_01_forward_jumps": 0.9, "sfu_0005_2FeetJump001": 0.9, "sfu_0005_JumpRope001": 0.9,
    "cmu_05_05_jete_en_tournant_ccrig": 0.9, "cmu_05_17_grand_jete_en_tournant_ccrig": 0.9,
    "bandai1_run_normal_001": 0.85, "bandai2_run_normal_001": 0.9, "bandai1_dash_active_001": 0.9,
    "bandai1_dash_normal_001": 0.85,
}


def _clip(path):
    imp = load_bvh(path)
    m = imp.motion
    if path.name.startswith("cmu_01_01"):   # frame 0 is a T-pose added by the conversion
        m = m.frames(1, m.n_frames)
    return imp.character, m


@pytest.mark.parametrize("path", mocap_params())
def test_flight_stages_match_the_marker_reference(path):
    ch, m = _clip(path)
    det = detect(m)
    fl = det.in_flight()
    ref = reference_flight(ch, m)
    # stages tile the motion
    assert det.stages[0].first == 0 and det.stages[-1].last == m.n_frames - 1
    assert all(a.last + 1 == b.first for a, b in zip(det.stages, det.stages[1:]))
    need = F1_AT_LEAST.get(path.stem)
    if need is not None:
        assert f1_score(fl, ref) >= need, (f1_score(fl, ref), count_runs(fl), count_runs(ref))
        assert abs(count_runs(fl) - count_runs(ref)) <= max(2, 0.3 * count_runs(ref))


@needs_mocap
@pytest.mark.parametrize("stem", ["sfu_0005_Jogging001", "sfu_0005_2FeetJump001"])
def test_where_detector_and_reference_disagree_the_com_sides_with_the_detector(stem):
    """Physics as the arbiter on the 120 fps SFU clips (the jogger's flights last 1-7 frames, so
    F1 against the marker reference stays near the reference's own spread, 0.66): the frames
    only the detector calls flight fall like the agreed flight frames (the COM at about -g),
    the frames only the reference calls flight are held up by the floor. Measured: jogging
    -8.4 against -8.1 agreed and -4.8; two-feet jumps -9.8 against -9.6 and -7.0 m/s^2."""
    ch, m = _clip(MOCAP / f"{stem}.bvh")
    fl, ref = detect(m).in_flight(), reference_flight(ch, m)
    a = com_vertical_acceleration(m)
    agreed, det_only, ref_only = (a[s].mean() for s in (fl & ref, fl & ~ref, ~fl & ref))
    assert (fl & ~ref).sum() >= 20 and (~fl & ref).sum() >= 20
    assert agreed < -7.0                                   # the arbiter sees flight as free fall
    assert abs(det_only - agreed) <= 1.0
    assert ref_only >= det_only + 2.0


@needs_mocap
def test_in_the_cartwheel_clip_the_references_extra_flight_frames_are_held_up():
    """CMU 05_06 (F1 0.815 though the reference agrees with itself to 0.908): the 38 frames only
    the reference calls flight are held up (measured +1.9 m/s^2 against -4.3 over the frames
    both call flight): a foot bearing weight 3-10 cm over its resting height, or flipped by
    the retarget, reads to the marker reference as lifted."""
    ch, m = _clip(MOCAP / "cmu_05_06_cartwheel_like_start_pirouettes_jete_ccrig.bvh")
    fl, ref = detect(m).in_flight(), reference_flight(ch, m)
    a = com_vertical_acceleration(m)
    assert (~fl & ref).sum() >= 30
    assert a[~fl & ref].mean() > 0.0 and a[~fl & ref].mean() >= a[fl & ref].mean() + 4.0


# the clips on their captured skeletons; the '_ccrig' ones are CMU subject 5 retargeted to
# Reallusion's Character Creator rig
ORIGINAL_SKELETONS = [p for p in mocap_params() if p.values[0] is None or "_ccrig" not in p.values[0].stem]


@pytest.mark.parametrize("path", ORIGINAL_SKELETONS)
def test_detected_flights_fall_at_g(path):
    """Physics on whole stages: over every detected flight of 0.1 s or more the COM follows a
    parabola that falls at g (within 3 m/s^2). Measured: 65 such flights over the 8 clips, all
    of them (CMU 01_01 -9.4 to -10.2, SFU -9.6 to -9.8, Bandai -6.9 to -11.6 m/s^2)."""
    ch, m = _clip(path)
    det = detect(m)
    long = [s for s in det.stages if s.fall is not None and (s.last - s.first + 1) / m.fps >= 0.1]
    assert not_falling_freely(det.stages, m.fps) == [], [(s.first, s.last, round(s.fall, 1)) for s in long]
    if path.stem != "bandai1_kick_normal_001":             # kicks: no flight
        assert long


@needs_mocap
def test_on_a_retarget_both_methods_call_a_held_pose_flight_and_the_fall_shows_it():
    """CMU 05_05 on the Character Creator rig: for 1.2 s (frames 139-209, longer than any
    jump's flight) the dancer balances on one foot with the other leg raised to 2 m, but the
    supporting foot's captured pose lies 7-13 cm over the floor (its toes 9-23 cm) and drifts
    9 cm. Detector and marker reference agree it is a flight (so F1 counts it as agreement);
    the COM says the body is held up: it falls at -1.9 m/s^2, not g."""
    ch, m = _clip(MOCAP / "cmu_05_05_jete_en_tournant_ccrig.bvh")
    det = detect(m)
    ref = reference_flight(ch, m)
    longest = max((s for s in det.stages if s.kind == "flight"), key=lambda s: s.last - s.first)
    assert (longest.last - longest.first + 1) / m.fps > 1.0
    assert ref[longest.first:longest.last + 1].mean() > 0.9
    assert longest.fall > -3.0 and longest in not_falling_freely(det.stages, m.fps)


@needs_mocap
def test_cli_detect_on_mocap(tmp_path, capsys):
    path = MOCAP / "sfu_0005_JumpRope001.bvh"
    out, plot = tmp_path / "d.json", tmp_path / "d.png"
    rc = main(["detect", str(path), "--json", str(out), "--plot", str(plot), "--min-frames", "6", "--tol", "0.02"])
    text = capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert rc == 0 and "stages:" in text and plot.stat().st_size > 10_000
    kinds = [s["kind"] for s in doc["stages"]]
    assert kinds.count("flight") >= 10 and doc["params"]["n"] == 6
    assert all(set(c) >= {"body", "shape", "first", "last", "world_point"} for c in doc["contacts"])
    rc = main(["detect", str(path), "--parts", "LeftFoot", "Tail"])
    assert rc == 2 and "unknown body 'Tail'" in capsys.readouterr().err
    for bad in (["--min-frames", "1"], ["--tol", "0"], ["--tol", "-0.1"]):
        assert main(["detect", str(path), *bad]) == 2


@needs_mocap
def test_noise_options_are_recorded_and_bounded():
    ch, m = _clip(MOCAP / "sfu_0005_2FeetJump001.bvh")
    base = detect(m)
    smooth = detect(m, smooth=2.0)
    tol = detect(m, noise_tol=True)
    ref = reference_flight(ch, m)
    assert 0 < base.params["jitter_m"] < 0.005              # mm-level marker jitter
    assert tol.params["e_used"] >= base.params["e_used"]
    for d in (smooth, tol):
        assert f1_score(d.in_flight(), ref) >= 0.9


@needs_mocap
def test_the_noise_options_hold_where_the_default_breaks():
    """5 mm of white noise per axis on the two-feet jumps (120 fps; flight truth: the clean
    clip's reference): the default's still points stop being still within e = 1 cm, its stances
    break into flights (measured F1 0.556, 58 flights for 24); smoothing over 2 frames (0.952)
    and the tolerance raised to four times the measured jitter (0.926) hold. The jitter
    estimate reads the noise's 3-D size (the median norm of a 3-D Gaussian: 1.54 sigma)."""
    ch, m = _clip(MOCAP / "sfu_0005_2FeetJump001.bvh")
    ref = reference_flight(ch, m)
    clean = detect(m).in_flight()
    noisy = with_jitter(m, 0.005)
    base, smooth, tol = detect(noisy), detect(noisy, smooth=2.0), detect(noisy, noise_tol=True)
    assert f1_score(base.in_flight(), ref) < 0.7 and count_runs(base.in_flight()) > 1.5 * count_runs(clean)
    for d in (smooth, tol):
        assert f1_score(d.in_flight(), ref) >= 0.9 and abs(count_runs(d.in_flight()) - count_runs(clean)) <= 2
    assert 1.3 * 0.005 <= tol.params["jitter_m"] <= 1.8 * 0.005 and tol.params["e_used"] > 0.025


@needs_mocap
def test_the_jitter_estimate_of_a_clean_30_fps_run_is_small():
    """At 30 fps a stance foot rolls between most frames; only the stillest 5% show the noise
    alone (the slowest fifth read this clean run as 9.3 mm, which noise_tol made e = 3.7 cm)."""
    ch, m = _clip(MOCAP / "bandai2_run_normal_001.bvh")
    assert detect(m, noise_tol=True).params["jitter_m"] < 0.0025
    assert detect(with_jitter(m, 0.003), noise_tol=True).params["jitter_m"] > 0.0035


def test_collar_f1_ignores_only_the_frames_next_to_reference_boundaries():
    import numpy as np
    ref = np.zeros(40, bool)
    ref[10:16] = ref[25:31] = True                     # two 6-frame flights
    late = np.roll(ref, 1)                             # every boundary one frame late
    assert f1_score(late, ref) == 2 * 10 / (2 * 10 + 2 + 2)
    assert f1_score(late, ref, collar=1) == 1.0
    missed = ref.copy()
    missed[25:31] = False                              # a whole flight missed is still counted
    assert f1_score(missed, ref, collar=2) == 2 * 2 / (2 * 2 + 2)
