"""Peak memory and time of `info`, `physics` and `detect` on a long BVH clip.

The clip is a CMU capture (../shared/mocap) repeated until the file has --mb megabytes; each
command runs in its own process and its peak resident memory comes from wait4's rusage. The
floor is the same interpreter and libraries on a preset (`info adult-male`).

    python benchmarks/long_clip_bench.py            # a 20 MB clip (about 30,000 frames)
    python benchmarks/long_clip_bench.py --mb 200   # the 200 MB of the hardening issue (minutes)
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CLIP = ROOT.parent / "shared" / "mocap" / "cmu_01_01_forward_jumps.bvh"
EXE = Path(sys.executable).with_name("sketchmotion")


def tiled(path: Path, megabytes: float) -> int:
    head, _, motion = CLIP.read_text().partition("MOTION")
    lines = motion.strip().splitlines()
    frame_time, data = lines[1], "\n".join(lines[2:]) + "\n"
    reps = max(1, int(megabytes * 2**20 // len(data)) + 1)
    with open(path, "w") as f:
        f.write(f"{head}MOTION\nFrames: {(len(lines) - 2) * reps}\n{frame_time}\n")
        for _ in range(reps):
            f.write(data)
    return (len(lines) - 2) * reps


def measure(args: list[str]) -> tuple[float, float, int]:
    """(peak RSS in MB, wall seconds, exit code) of one command in its own process."""
    t = time.perf_counter()
    proc = subprocess.Popen([str(EXE)] + args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    return usage.ru_maxrss / 1024, time.perf_counter() - t, os.waitstatus_to_exitcode(status)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mb", type=float, default=20.0, help="size of the clip in megabytes (default 20)")
    a = ap.parse_args()
    if not CLIP.is_file():
        print(f"(skipped: {CLIP} not found)")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        clip = Path(tmp) / "long.bvh"
        frames = tiled(clip, a.mb)
        size = clip.stat().st_size / 2**20
        floor, _, _ = measure(["info", "adult-male"])
        print(f"clip: {size:.0f} MB, {frames:,} frames; floor (interpreter, torch, scipy): {floor:.0f} MB")
        print(f"{'command':<10}{'peak MB':>10}{'above floor':>13}{'x file':>8}{'seconds':>9}{'exit':>6}")
        for cmd in (["info"], ["physics", "--no-plot", "-o", str(Path(tmp) / "p.csv")], ["detect"]):
            peak, secs, rc = measure([cmd[0], str(clip)] + cmd[1:])
            print(f"{cmd[0]:<10}{peak:10.0f}{peak - floor:13.0f}{peak / size:8.1f}{secs:9.1f}{rc:6d}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
