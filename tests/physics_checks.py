"""Issue-level physics checks shared by the example tests: the between-frames figures of a
solution's flights (kinematics/between.py, read from the rigid bodies)."""
from __future__ import annotations


def assert_physical_between_frames(between: dict) -> None:
    """Every flight's L within 1% of its mean by central differences of the rigid bodies (0.02
    kg m^2/s where |L| < 2), the C2-interpolated COM within 3 mm of the ballistic path; segments
    turning at most 40 degrees per 1/30 s at the 99th percentile and never more than 90."""
    assert between["flights"] and all("angular_momentum_deviation" in f for f in between["flights"])
    for f in between["flights"]:
        if f["angular_momentum_magnitude"] >= 2.0:
            assert f["angular_momentum_relative"] <= 0.01, f
        else:
            assert f["angular_momentum_deviation"] <= 0.02, f
        assert f["smooth_com_off_path"] <= 3e-3, f
    r = between["segment_rotation"]
    assert r["p99_deg_per_30th_s"] <= 40.0 and r["max_deg_per_30th_s"] <= 90.0, r
