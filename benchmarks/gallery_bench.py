"""Every shipped example synthesized with the default options, one table: frames, how long the
motion plays, solve seconds and their ratio (below 1: the solve is faster than the motion
plays), iterations, status, and the between-frames figures of its flights read from the rigid
bodies (L's largest deviation, relative where |L| >= 2 kg m^2/s; the C2-interpolated COM's
largest distance from the ballistic path, mm). ``--only NAME ...`` picks examples; ``--pictures
DIR`` also writes each example's sketch-above-result poses (DIR/<name>.png, docs/gallery's) and
``--animations DIR`` its motion as a small GIF (DIR/<name>.gif: 240x180, every other frame).
``--ipopt`` also solves each example with ``--backend casadi`` from the same default start
(IPOPT, exact Hessian, MUMPS; its seconds include building the CasADi functions, capped at
``--ipopt-seconds`` of IPOPT's own time): status, iterations, seconds, and its objective over
torch's."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import sketchmotion as sm
from sketchmotion.examples import example_names, example_path


def animate(sol, path: Path) -> None:
    """The motion as a 240x180 GIF of every other frame, in real time (each shown frame lasts
    two frames' time)."""
    from sketchmotion.render import render_motion, save_frames
    path.parent.mkdir(parents=True, exist_ok=True)
    m = sol.motion
    imgs = render_motion(m, 240, 180, frames=list(range(0, m.n_frames, 2)), progress=False,
                         environment=sol.detection.environment)
    save_frames(imgs, path, fps=m.fps / 2)


def ipopt_row(sk, max_seconds: float) -> dict:
    """The example solved by IPOPT (exact Hessian) from synthesize's default start."""
    from sketchmotion.solve.casadi_solver import IpoptOptions
    t = time.perf_counter()
    sol = sm.synthesize(sk, backend="casadi", progress=False,
                        options=IpoptOptions(hessian="exact", max_seconds=max_seconds))
    return {"ipopt_seconds": time.perf_counter() - t, "ipopt_status": sol.report.status,
            "ipopt_iterations": sol.report.iterations, "ipopt_objective": sol.report.objective}


def row(name: str, pictures: Path | None = None, animations: Path | None = None,
        ipopt_seconds: float | None = None) -> dict:
    sk = sm.load_sketch(example_path(name))
    t = time.perf_counter()
    sol = sm.synthesize(sk, progress=False)
    solve = time.perf_counter() - t
    b = sol.quality()["between_frames"]
    plays = sk.n_frames / sk.fps
    if pictures is not None:
        pictures.mkdir(parents=True, exist_ok=True)
        sol.poses_figure().savefig(pictures / f"{name}.png", dpi=60)
    if animations is not None:
        animate(sol, animations / f"{name}.gif")
    out = {"name": name, "character": sk.character.name, "frames": sk.n_frames, "plays": plays, "solve": solve,
           "ratio": solve / plays, "iterations": sol.report.iterations, "status": sol.report.status,
           "objective": sol.report.objective,
           "L": max((f.get("angular_momentum_deviation_read", 0.0) for f in b["flights"]), default=0.0),
           "com_mm": 1000 * b["flight_smooth_com_off_path"]}
    if ipopt_seconds is not None:
        out.update(ipopt_row(sk, ipopt_seconds))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", help="these examples only")
    ap.add_argument("--pictures", type=Path, help="write DIR/<example>.png: the sketch above the result")
    ap.add_argument("--animations", type=Path, help="write DIR/<example>.gif: the motion, 240x180")
    ap.add_argument("--ipopt", action="store_true", help="also solve each example with IPOPT (exact Hessian)")
    ap.add_argument("--ipopt-seconds", type=float, default=1800.0, help="IPOPT's own time limit per example")
    args = ap.parse_args(argv)
    names = args.only or example_names()
    unknown = sorted(set(names) - set(example_names()))
    if unknown:
        print(f"unknown examples: {', '.join(unknown)}", file=sys.stderr)
        return 2
    print(f"{'example':<24} {'character':<12} {'frames':>6} {'plays s':>7} {'solve s':>7} {'solve/plays':>11} "
          f"{'iters':>5} {'status':<14} {'L dev':>8} {'COM mm':>6}"
          + (f" | {'IPOPT s':>7} {'iters':>5} {'status':<14} {'obj / torch':>11}" if args.ipopt else ""))
    total = {"plays": 0.0, "solve": 0.0}
    for name in names:
        r = row(name, args.pictures, args.animations, args.ipopt_seconds if args.ipopt else None)
        total["plays"] += r["plays"]
        total["solve"] += r["solve"]
        print(f"{r['name']:<24} {r['character']:<12} {r['frames']:>6} {r['plays']:>7.2f} {r['solve']:>7.1f} "
              f"{r['ratio']:>11.2f} {r['iterations']:>5} {r['status']:<14} {r['L']:>8.1e} {r['com_mm']:>6.2f}"
              + (f" | {r['ipopt_seconds']:>7.1f} {r['ipopt_iterations']:>5} {r['ipopt_status']:<14} "
                 f"{r['ipopt_objective'] / r['objective']:>11.4f}" if args.ipopt else ""), flush=True)
    print(f"{'all':<24} {'':<12} {'':>6} {total['plays']:>7.2f} {total['solve']:>7.1f} "
          f"{total['solve'] / total['plays']:>11.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
