"""The ``sketchmotion`` command line."""
from __future__ import annotations

import argparse
import json
import os
import sys
import warnings
from pathlib import Path

import numpy as np

from .errors import SketchmotionError
from .limits import CLIP_FRAMES_MAX, SKETCH_FRAMES_MAX


def _load_motion(path: str, character: str | None = None, scale: float | None = None,
                 max_frames: int | None = None):
    """(Motion, import report or None) from a BVH file, a DeepMimic clip (a .txt file, or
    'deepmimic:NAME' for one that pybullet ships), or a sketch file or example's name (its
    interpolated motion: look at a sketch, or at its stages, before synthesizing it), with an
    optional character spec (a sketch's root keys then follow its stance)."""
    from .character import resolve_character

    if _names_deepmimic(path):
        if character or scale is not None:
            raise SketchmotionError("--character and --scale apply to BVH files and sketches; a DeepMimic clip "
                                    "has its own humanoid, in metres")
        from .io.deepmimic import clip_paths, load_deepmimic
        if path.startswith("deepmimic:"):
            clips = clip_paths()
            name = path.split(":", 1)[1]
            if name not in clips:
                raise SketchmotionError(f"{path!r}: no such DeepMimic clip; pybullet ships: "
                                        + ", ".join(f"deepmimic:{n}" for n in clips))
            path = str(clips[name])
        return load_deepmimic(path), None
    ch = resolve_character(character) if character else None
    if _names_sketch(path) or path.lower().endswith((".json", ".toml")):   # the sketch reader's errors
        from .retarget import retarget_sketch
        from .synthesis import resolve_sketch
        if scale is not None:
            raise SketchmotionError("--scale applies to BVH files; a sketch is in metres")
        sk = resolve_sketch(path, max_frames=max_frames)
        return (retarget_sketch(sk, ch) if ch is not None else sk).interpolate(), None
    from .io.bvh import load_bvh
    imp = load_bvh(path, character=ch, scale=scale, max_frames=max_frames)
    return imp.motion, imp.report


MOTION_HELP = ("a .bvh file, a DeepMimic clip (.txt, or deepmimic:NAME: jump, run, ... as pybullet ships them), "
               "or a sketch file (.json/.toml) or example's name: its interpolated motion")


def _names_deepmimic(target: str) -> bool:
    """Whether ``target`` names a DeepMimic clip: 'deepmimic:NAME' or a .txt file."""
    return target.startswith("deepmimic:") or target.lower().endswith(".txt")


def _frame_range(spec: str | None, n: int) -> range:
    if not spec:
        return range(n)
    try:
        a, _, b = spec.partition(":")
        start = int(a) if a else 0
        stop = int(b) if b else n
    except ValueError:
        raise SketchmotionError(f"--frames takes START:STOP (e.g. 1:400), got {spec!r}") from None
    if not (0 <= start < stop <= n):
        raise SketchmotionError(f"--frames {spec}: need 0 <= START < STOP <= {n} (the motion's frames)")
    return range(start, stop)


def cmd_info(args) -> int:
    from .character import PRESETS, resolve_character

    target = args.target
    if target.lower().endswith(".bvh") or _names_deepmimic(target):
        motion, report = _load_motion(target, args.character, args.scale, args.max_frames)
        info = {"file": target, "frames": motion.n_frames, "fps": motion.fps,
                "duration_s": motion.duration, "character": motion.character.summary()}
        if report is not None:
            info["import"] = report.to_dict()
    elif _names_sketch(target):
        from .synthesis import resolve_sketch
        sk = resolve_sketch(target)
        info = {"file": target, "sketch": sk.name, "frames": sk.n_frames, "fps": sk.fps,
                "keyframes": [{"frame": k.frame, "values": sorted(k.values)} for k in sk.keyframes],
                "character": sk.character.summary()}
    else:
        info = {"character": resolve_character(target).summary()}
        if target in PRESETS:
            info["preset"] = target
    if args.json:
        print(json.dumps(info, indent=1))
    else:
        _print_info(info)
    return 0


def _names_sketch(target: str) -> bool:
    """Whether ``target`` is an example's name or a sketch file (.json/.toml)."""
    from .examples import example_names
    if target in example_names():
        return True
    if not target.lower().endswith((".json", ".toml")):
        return False
    try:
        text = Path(target).read_text()
    except OSError:
        return False
    return "sketchmotion-sketch" in text


def _print_info(info: dict) -> None:
    ch = info["character"]
    if "file" in info:
        print(f"file        {info['file']}")
    if "frames" in info:
        print(f"frames      {info['frames']} at {info['fps']:.6g} fps"
              + (f" ({info['duration_s']:.3f} s)" if "duration_s" in info else ""))
    print(f"character   {ch['name']}: {ch['bodies']} bodies, {ch['dofs']} DOFs "
          f"({ch['dof_kinds']['translations']} translations, {ch['dof_kinds']['quaternion_joints']} "
          f"quaternion joints, {ch['dof_kinds']['euler_angles']} Euler angles)")
    print(f"mass        {ch['total_mass_kg']:.3f} kg, zero-pose height {ch['zero_pose_height_m']:.3f} m")
    imp = info.get("import")
    if imp:
        print(f"units       {imp['units']} (x{imp['scale']:g} m), position channels: {imp['position_mode']}"
              + (f", root {imp['merged_root']!r} merged into its child" if imp["merged_root"] else ""))
        if imp["unmapped"]:
            print(f"unmapped    {', '.join(imp['unmapped'])} (mass class inherited from the parent)")
        if imp["missing_segments"]:
            print(f"missing     {', '.join(imp['missing_segments'])} (mass given to the other segments)")
        if imp["dropped_translations"]:
            print("dropped     time-varying joint translations: "
                  + ", ".join(f"{k} ({v * 1000:.1f} mm)" for k, v in imp["dropped_translations"].items()))
    if "keyframes" in info:
        for k in info["keyframes"]:
            print(f"keyframe    {k['frame']:5d}: {', '.join(k['values'])}")


def _between(motion, substeps: int) -> dict:
    """The between-frames figures of a motion over its detected stages (no flights where detection
    cannot read it: too short a clip)."""
    from .detect import detect
    from .errors import DetectionError
    from .kinematics.between import DEFAULT_SUBSTEPS, between_frames
    substeps = DEFAULT_SUBSTEPS if substeps is None else substeps
    try:
        stages = [(s.kind, s.first, s.last) for s in detect(motion).stages]
    except DetectionError:
        stages = []
    return between_frames(motion.character, motion.q, motion.fps, stages, substeps)


def _print_between(b: dict) -> None:
    out = sys.stderr
    r = b["segment_rotation"]
    print(f"segment rotation per frame: max {r['max_deg']:.1f} deg ({r['max_deg_per_s']:.0f} deg/s, "
          f"{r['max_body']}, frames {r['max_frame']}-{r['max_frame'] + 1}), 99th percentile {r['p99_deg']:.1f} deg "
          f"({r['p99_deg_per_30th_s']:.1f} per 1/30 s)", file=out)
    shown = [f for f in b["flights"] if "angular_momentum_deviation" in f]
    if len(shown) > 8:
        print(f"{len(shown)} flights; the 8 with the largest angular momentum deviation (all in --json):", file=out)
        shown = sorted(shown, key=lambda f: -f["angular_momentum_deviation_read"])[:8]
    for f in shown:
        off = f" smooth COM (x{b['substeps']}) off its ballistic path {1000 * f['smooth_com_off_path']:.2f} mm" \
            if "smooth_com_off_path" in f else ""
        rel = f" ({100 * f['angular_momentum_relative']:.2f}%)" if f["angular_momentum_magnitude"] >= 2.0 else ""
        print(f"flight {f['first']}-{f['last']}: L by central differences |L| {f['angular_momentum_magnitude']:.3f}, "
              f"deviation {f['angular_momentum_deviation']:.4f} kg m^2/s{rel};" + off, file=out)


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a positive whole number, got {text!r}")
    return n


def _substeps(text: str) -> int:
    """argparse type of --substeps: a whole number in 1..MAX_SUBSTEPS (checked before any file is read)."""
    from .kinematics.between import MAX_SUBSTEPS, check_substeps
    try:
        return check_substeps(int(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--substeps takes a whole number of samples per frame from 1 to "
                                         f"{MAX_SUBSTEPS}, got {text!r}") from None


def cmd_physics(args) -> int:
    motion, _ = _load_motion(args.motion, args.character, args.scale, args.max_frames)
    phys = motion.physics()
    between = _between(motion, args.substeps)
    if args.json:
        doc = {"fps": motion.fps, "frames": motion.n_frames, "units": {
            "com": "m", "com_velocity": "m/s", "linear_momentum": "kg m/s", "angular_momentum": "kg m^2/s"},
            "frame": "world, Y up; angular momentum about the COM",
            "total_mass_kg": motion.character.total_mass}
        doc.update({k: v.tolist() for k, v in phys.items()})
        doc["between_frames"] = between
        _write_out(args.output, [json.dumps(doc)])
    else:
        cols = ["frame", "time_s"] + [f"{k}_{a}" for k in phys for a in "xyz"]

        def rows():                        # a block of rows at a time: long clips stay small
            yield ",".join(cols) + "\n"
            for a in range(0, motion.n_frames, 4096):
                b = min(a + 4096, motion.n_frames)
                data = np.column_stack([np.arange(a, b), motion.times[a:b]] + [phys[k][a:b] for k in phys])
                yield "".join(",".join(f"{x:.9g}" for x in row) + "\n" for row in data)
        _write_out(args.output, rows())
    if not args.no_plot:
        from .render import plot_physics
        # by default beside the table when it goes to a file, else in the working directory
        where = Path(args.output).parent if args.output else Path()
        plot = Path(args.plot) if args.plot else where / (Path(args.motion).stem + "_physics.png")
        plot_physics(phys, motion.fps, plot, title=Path(args.motion).name)
        print(f"plot: {plot}", file=sys.stderr)
    _print_between(between)
    return 0


def _write_out(path: str | None, pieces) -> None:
    """Text pieces to ``path`` (atomically: a temporary file renamed into place) or stdout."""
    if not path:
        for piece in pieces:
            sys.stdout.write(piece)
        return
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "w") as f:
            for piece in pieces:
                f.write(piece)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def cmd_render(args) -> int:
    from .render import render_motion, save_frames
    from .render.scene import contact_markers
    from .render.video import check_output

    out = check_output(args.output)          # before any frame is rendered
    motion, _ = _load_motion(args.motion, args.character, args.scale, args.max_frames)
    frames = _frame_range(args.frames, motion.n_frames)
    step = args.every or max(1, int(round(motion.fps / args.fps)))
    idx = list(frames)[::step]
    markers = ()
    if args.contacts:
        from .detect import detect
        markers = contact_markers(detect(motion))
    imgs = render_motion(motion, args.width, args.height, frames=idx, show_com=not args.no_com,
                         markers=markers, progress=not args.quiet)
    save_frames(imgs if out.suffix.lower() != ".png" else imgs[0], out, fps=motion.fps / step)
    print(f"wrote {out} ({len(idx)} frames at {motion.fps / step:.3g} fps)", file=sys.stderr)
    return 0


def _detection_arguments(s) -> None:
    """The detection settings that ``detect`` and ``synthesize`` share."""
    s.add_argument("--parts", nargs="+", help="constrainable bodies (default: a sketch's parts, else feet, toes, hands)")
    s.add_argument("--min-frames", type=int, help="n: minimal frames of a constraint (default: 50 ms, >= 2)")
    s.add_argument("--tol", type=float, default=0.01, help="e: intersection tolerance in metres (0.01)")


def _sketch_parts(path: str, max_frames: int | None) -> list[str] | None:
    """The parts a sketch file or example names (None for motion files or a sketch without)."""
    if not (_names_sketch(path) or path.lower().endswith((".json", ".toml"))):
        return None
    from .synthesis import resolve_sketch
    return list(resolve_sketch(path, max_frames=max_frames).parts) or None


def cmd_detect(args) -> int:
    from .detect import detect
    from .detect.fall import FREE_FALL_TOL, not_falling_freely

    motion, _ = _load_motion(args.motion, args.character, args.scale, args.max_frames)
    if args.ground.lower() == "auto":
        ground: float | str | None = "auto"
    elif args.ground.lower() == "none":
        ground = None
    else:
        try:
            ground = float(args.ground)
        except ValueError:
            raise SketchmotionError(f"--ground takes auto, none or a height in metres, got {args.ground!r}") from None
    parts = args.parts or _sketch_parts(args.motion, args.max_frames)
    det = detect(motion, parts=parts, n=args.min_frames, e=args.tol, ground=ground, smooth=args.smooth,
                 noise_tol=args.noise_tol)
    if args.json:
        det.save(args.json)
    captured = not _names_sketch(args.motion)     # a sketch's flights fall as drawn: synthesis makes it g
    odd = not_falling_freely(det.stages, motion.fps) if captured else []
    if args.plot:
        from .render import plot_physics
        plot_physics(motion.physics(), motion.fps, args.plot, title=Path(args.motion).name,
                     stages=det.stage_bands(), not_free=[(s.first, s.last) for s in odd])
    by = {}
    for c in det.contacts:
        by.setdefault((c.body, c.category, c.shape), []).append(c)
    print(f"{motion.n_frames} frames at {motion.fps:g} fps; n={det.params['n']} e={det.params['e_used']:g} m "
          f"floor={det.params['ground'] if det.params['ground'] is None else round(det.params['ground'], 4)}")
    print(f"{len(det.contacts)} contacts:")
    for (body, cat, shape), cs in sorted(by.items()):
        frames = sum(c.last - c.first + 1 for c in cs)
        print(f"  {body:<28} {cat:<10} {shape:<5} x{len(cs):<4} {frames:6d} frames")
    print(f"{len(det.stages)} stages:")
    for st in det.stages:
        fall = "" if st.fall is None else f"  COM falls at {st.fall:+.1f} m/s^2"
        print(f"  {st.kind:<6} {st.first:6d} .. {st.last:<6d} ({(st.last - st.first + 1) / motion.fps:.3f} s){fall}")
    if odd:
        print("warning: flights whose COM does not fall at g (-9.81 +- " f"{FREE_FALL_TOL:g} m/s^2): "
              + ", ".join(f"{st.first}..{st.last} ({st.fall:+.1f})" for st in odd[:6]) + (" ..." if len(odd) > 6 else "")
              + ". Slower: something the detector cannot see holds the body up (a supporting foot captured "
                "off the floor, a hand on a prop); faster: the clip's timing or scale is off.", file=sys.stderr)
    return 0


def _weights(items: list[str]) -> dict:
    """``--weight NAME=VALUE`` options as a dict (the names and values are checked by synthesize)."""
    out = {}
    for item in items:
        name, _, value = (x.strip() for x in item.partition("="))
        try:
            out[name] = float(value)
        except ValueError:
            name = ""
        if not name:
            raise ValueError(f"--weight {item!r}: give NAME=NUMBER, e.g. --weight pressure=10")
    return out


def cmd_synthesize(args) -> int:
    from .io.bvh import write_bvh
    from .io.outdir import RUN_FILES, RunFolder
    from .problem.build import check_weights
    from .render import plot_physics, save_figure
    from .solve import SolveOptions
    from .synthesis import synthesize

    weights = _weights(args.weight or [])
    if args.free_ends:
        weights["rest"] = 0.0
    check_weights(weights)                          # before anything is written
    # writable, no folder where a file goes: checked before the solve
    run = RunFolder(args.output, [n for n in RUN_FILES if args.render or n != "motion.mp4"])
    out = Path(args.output)
    prior = None if args.no_prior else "default"
    if args.prior_store and not args.no_prior:
        from .prior import default_prior
        prior = default_prior(args.prior_store)
    options = None
    if args.max_iterations is not None:
        if args.backend == "casadi":
            from .solve.casadi_solver import IpoptOptions
            options = IpoptOptions(max_iterations=args.max_iterations)
        else:
            options = SolveOptions(max_iterations=args.max_iterations)
    from .detect import DetectOptions
    from .retime import parse_durations
    from .synthesis import refine, resolve_sketch
    detection = DetectOptions(parts=args.parts, n=args.min_frames, e=args.tol)
    durations = parse_durations(args.stage_duration)
    sketch = resolve_sketch(args.sketch, args.max_frames)
    passes = [Path(k) for k in args.refine or ()]
    if not passes and not args.first_pass:
        from .examples import example_names, example_passes
        passes = example_passes(str(args.sketch)) if str(args.sketch) in example_names() else []
    if passes and args.backend != "torch":
        raise ValueError("--refine runs on the torch backend")
    from .motion import load_keyframes
    # keys files checked before any solve (against the retimed sketch's frames after a retiming)
    later = [load_keyframes(k, sketch) for k in passes] if not durations else None
    sol = synthesize(sketch, args.character, backend=args.backend, prior=prior, options=options,
                     weights=weights or None, start=args.start, progress=not args.quiet,
                     max_frames=args.max_frames, detection=detection, stage_durations=durations or None)
    for i, keys in enumerate([None] + passes):
        if keys is not None:
            sol = refine(sol, later[i - 1] if later else load_keyframes(keys, sol.sketch), options=options,
                         progress=not args.quiet)
        r = sol.report
        label = (f"pass {i + 1}" + (f" ({keys.name})" if keys else "") + ": ") if passes else ""
        print(f"{label}{r.status}: {r.iterations} iterations, {r.seconds:.1f} s, objective {r.objective:.4g}"
              + (f" ({r.message})" if r.message else ""), file=sys.stderr)
    det = sol.detection
    with run:                                      # all of this run's files, or the folder as it was
        write_bvh(sol.motion, run.path("motion.bvh"))
        sol.save_report(run.path("report.json"))
        plot_physics(sol.motion.physics(), sol.motion.fps, run.path("momentum.png"),
                     title=f"{sol.motion.name} (synthesized)", stages=det.stage_bands() if det is not None else ())
        save_figure(sol.poses_figure(), run.path("poses.png"))
        if args.render:
            from .render import render_motion, save_frames
            from .render.scene import contact_markers
            markers = contact_markers(det) if det is not None else ()
            imgs = render_motion(sol.motion, 640, 480, markers=markers, progress=not args.quiet,
                                 environment=sol.detection.environment)
            save_frames(imgs, run.path("motion.mp4"), fps=sol.motion.fps)
    print(f"wrote {out}: motion.bvh, report.json, momentum.png, poses.png" + (", motion.mp4" if args.render else ""),
          file=sys.stderr)
    return 0 if r.status == "converged" or not r.violated else 3


def _keys(text: str):
    """argparse type of sketch-from's --keys: 'root' or a number of full-pose keys (>= 2)."""
    if text == "root":
        return "root"
    try:
        if _positive_int(text) >= 2:
            return int(text)
    except argparse.ArgumentTypeError:
        pass
    raise argparse.ArgumentTypeError(f"--keys takes 'root' or a number of full-pose keys of at least 2, got {text!r}")


def cmd_sketch_from(args) -> int:
    from .capture.sketch_from import clip_detection, clip_window, sketch_from_clip
    from .io.bvh import load_bvh

    if not args.clip.lower().endswith(".bvh"):
        raise SketchmotionError(f"{args.clip}: sketch-from reads a captured clip (.bvh)")
    motion = load_bvh(args.clip, scale=args.scale, max_frames=args.max_frames).motion
    det = clip_detection(motion)
    if args.frames:
        r = _frame_range(args.frames, motion.n_frames)
        frames = (r.start, r.stop - 1)
    else:
        frames = clip_window(motion, det, args.flight, args.flights)[:2]
    sk = sketch_from_clip(motion, det, args.character, args.keys, frames=frames, fps=args.fps)
    sk.save(args.output)
    print(f"{args.output}: {sk.n_frames} frames at {sk.fps:g} fps for {sk.character.name} from {args.clip} "
          f"frames {frames[0]}..{frames[1]}; {len(sk.keyframes)} keys at frames "
          + ", ".join(str(k.frame) for k in sk.keyframes))
    return 0


def cmd_clean(args) -> int:
    from .capture.clean import clean_clip, report_lines
    from .io.bvh import bvh_to_motion, read_bvh_file, write_bvh_as

    if not args.clip.lower().endswith(".bvh"):
        raise SketchmotionError(f"{args.clip}: clean reads a captured clip (.bvh)")
    if not args.output.lower().endswith(".bvh"):
        raise SketchmotionError(f"-o {args.output}: clean writes a .bvh file")
    bvh = read_bvh_file(args.clip, args.max_frames)
    imp = bvh_to_motion(bvh, scale=args.scale)
    frames = None
    if args.frames:
        r = _frame_range(args.frames, imp.motion.n_frames)
        frames = (r.start, r.stop - 1)
    out = clean_clip(imp.motion, fps=args.fps, frames=frames, progress=not args.quiet)
    report = args.report or str(Path(args.output).with_suffix(".json"))
    write_bvh_as(out.motion, bvh, args.output, imp.report.scale)
    _write_out(report, [json.dumps(out.report, indent=1)])
    print("\n".join(report_lines(out.report)))
    print(f"wrote {args.output} ({out.motion.n_frames} frames at {out.motion.fps:g} fps, {imp.report.units}) "
          f"and {report}", file=sys.stderr)
    return 0 if all(s == "converged" for s in out.statuses) else 3


def cmd_prior(args) -> int:
    from pose_prior import PoseStore, default_path

    path = Path(args.store) if args.store else default_path()
    if args.action == "build":
        import time

        from .prior import DEEPMIMIC, build_seed
        t = time.perf_counter()
        with PoseStore(path) as st:
            counts = build_seed(args.sources or [DEEPMIMIC], st, progress=not args.quiet)
            total = len(st)
        for name, k in counts.items():
            print(f"  {name:<48} {k:3d} transitions")
        print(f"added {sum(counts.values())} examples from {len(counts)} clips in {time.perf_counter() - t:.1f} s; "
              f"{total} in {path}")
        return 0
    if not path.exists():
        raise SketchmotionError(f"no pose store at {path}: run 'sketchmotion prior build' first")
    with PoseStore(path) as st:
        exs = st.examples()
        info = {"store": str(path), "examples": len(exs), "by_source": st.counts(),
                "by_skeleton": {}, "by_clip": {}}
        for e in exs:
            info["by_skeleton"][e.skeleton or "-"] = info["by_skeleton"].get(e.skeleton or "-", 0) + 1
            info["by_clip"][e.label] = info["by_clip"].get(e.label, 0) + 1
    if args.json:
        print(json.dumps(info, indent=1))
    else:
        print(f"{info['store']}: {info['examples']} examples")
        for key in ("by_source", "by_skeleton", "by_clip"):
            print(f"{key.replace('_', ' ')}: " + ", ".join(f"{k} {v}" for k, v in info[key].items()))
    return 0


def cmd_examples(args) -> int:
    from .examples import example_names, example_path
    from .motion import load_sketch

    for name in example_names():
        sk = load_sketch(example_path(name))
        keyed = sorted({v for k in sk.keyframes for v in k.values})
        print(f"{name:<14} {sk.n_frames:4d} frames at {sk.fps:g} fps, {len(sk.keyframes)} keyframes "
              f"setting {', '.join(keyed)} ({sk.character.name})")
    return 0


def cmd_export(args) -> int:
    from .character import resolve_character, save_character
    from .character.fileformat import character_to_dict

    src = args.source
    if src.lower().endswith(".bvh"):
        from .io.bvh import load_bvh
        ch = load_bvh(src, scale=args.scale).character
    else:
        ch = resolve_character(src)
    if args.format == "mjcf":
        from .io.mjcf import character_to_mjcf
        text = character_to_mjcf(ch)
        if args.output:
            Path(args.output).write_text(text)
        else:
            sys.stdout.write(text)
    else:
        if args.output:
            save_character(ch, args.output)
        else:
            print(json.dumps(character_to_dict(ch), indent=1))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sketchmotion", description="Physics-respecting character motion from "
                                "simple animations (Liu & Popovic 2002).")
    sub = p.add_subparsers(dest="command", required=True)

    def motion_opts(sp):
        sp.add_argument("--character", help="preset name or character file; default: built from the BVH (or the sketch's)")
        sp.add_argument("--scale", type=float, help="metres per BVH unit (default: detected)")
        sp.add_argument("--max-frames", type=_positive_int, metavar="N",
                        help=f"refuse clips longer than N frames (default {CLIP_FRAMES_MAX:,}; sketches {SKETCH_FRAMES_MAX:,})")

    s = sub.add_parser("info", help="summary of a preset, character file, sketch or BVH motion")
    s.add_argument("target", help="preset (adult-male, ...), .json/.toml character or sketch, example, .bvh, "
                   "or a DeepMimic clip (.txt or deepmimic:NAME)")
    s.add_argument("--json", action="store_true")
    motion_opts(s)
    s.set_defaults(func=cmd_info)

    s = sub.add_parser("physics", help="per-frame COM, linear and angular momentum of a BVH motion or a sketch")
    s.add_argument("motion", help=MOTION_HELP)
    s.add_argument("--json", action="store_true", help="JSON instead of CSV")
    s.add_argument("-o", "--output", help="write the table here instead of stdout")
    s.add_argument("--plot", help="plot path (default: MOTION_physics.png beside -o's file, or here)")
    s.add_argument("--no-plot", action="store_true")
    s.add_argument("--substeps", type=_substeps, metavar="K",
                   help="samples per frame of the smooth (C2) interpolant whose flight COM is checked against "
                        "the ballistic path (1-1000, default 8)")
    motion_opts(s)
    s.set_defaults(func=cmd_physics)

    s = sub.add_parser("render", help="render a BVH motion or a sketch to .mp4, .gif or .png")
    s.add_argument("motion", help=MOTION_HELP)
    s.add_argument("-o", "--output", required=True)
    s.add_argument("--frames", help="START:STOP frame range")
    s.add_argument("--fps", type=float, default=30.0, help="target video frame rate (frames are skipped)")
    s.add_argument("--every", type=int, help="render every N-th frame (overrides --fps)")
    s.add_argument("--width", type=int, default=640)
    s.add_argument("--height", type=int, default=480)
    s.add_argument("--no-com", action="store_true", help="hide the COM marker")
    s.add_argument("--contacts", action="store_true", help="detect constraints and show them as markers")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    motion_opts(s)
    s.set_defaults(func=cmd_render)

    s = sub.add_parser("detect", help="positional/sliding constraints and ground/flight stages of a motion")
    s.add_argument("motion", help=MOTION_HELP)
    _detection_arguments(s)
    s.add_argument("--ground", default="auto", help="floor height: auto, none, or metres")
    s.add_argument("--smooth", type=float, default=0.0, help="Gaussian smoothing (frames) before detection")
    s.add_argument("--noise-tol", action="store_true", help="raise the tolerance to 4x the measured jitter")
    s.add_argument("--json", help="write the contacts and stages here")
    s.add_argument("--plot", help="momentum plot with the stages shaded")
    motion_opts(s)
    s.set_defaults(func=cmd_detect)

    s = sub.add_parser("prior", help="the transition-pose prior: build the seed database, show what it holds")
    s.add_argument("action", choices=["build", "info"])
    s.add_argument("--from", dest="sources", nargs="+",
                   help="'deepmimic' (pybullet's clips; the default) and/or BVH files or folders")
    s.add_argument("--store", help="the SQLite store (default: the user data directory)")
    s.add_argument("--json", action="store_true")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_prior)

    s = sub.add_parser("synthesize", help="synthesize a physical motion from a sketch file or example")
    s.add_argument("sketch", help="sketch file (.json/.toml) or an example's name (see 'examples')")
    s.add_argument("-o", "--output", required=True, help="output folder")
    s.add_argument("--character", help="preset or character file instead of the sketch's (root keys scaled to its stance)")
    s.add_argument("--backend", choices=["torch", "casadi"], default="torch")
    s.add_argument("--render", action="store_true", help="also write motion.mp4")
    s.add_argument("--no-prior", action="store_true", help="no transition poses from the pose prior")
    s.add_argument("--start", choices=("crouch", "sketch"), default="crouch",
                   help="the solve's starting point: the sketch with the crouches a jump needs (default), or as it is")
    s.add_argument("--free-ends", action="store_true",
                   help="no pull towards the sketch's pose at the first and last frame (by default the motion "
                        "begins and ends in it where it is at rest there)")
    s.add_argument("--prior-store", help="the prior's SQLite store (default: the user data directory)")
    s.add_argument("--max-iterations", type=int, help="solver iterations (default: the backend's)")
    s.add_argument("--max-frames", type=_positive_int, metavar="N",
                   help=f"refuse sketches longer than N frames (default {SKETCH_FRAMES_MAX:,})")
    s.add_argument("--weight", action="append", metavar="NAME=VALUE",
                   help="an objective weight (repeatable; the names are sketchmotion.problem.DEFAULT_WEIGHTS'), "
                        "e.g. pressure=10 keeps the push under the feet (off by default)")
    _detection_arguments(s)
    s.add_argument("--stage-duration", action="append", metavar="K=SECONDS",
                   help="stretch or shrink detected stage K (0: the first) to SECONDS before the solve (repeatable)")
    s.add_argument("--refine", action="append", metavar="KEYS.json",
                   help="a later pass: these keyframes added and solved again from the result, the first pass's "
                        "constraints kept (repeatable; an example's shipped passes run unless --first-pass)")
    s.add_argument("--first-pass", action="store_true", help="do not run an example's shipped later passes")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_synthesize)

    s = sub.add_parser("sketch-from", help="the sparse sketch of a captured clip (BVH), on a preset character")
    s.add_argument("clip", help="a .bvh file")
    s.add_argument("--keys", type=_keys, default="root",
                   help="'root' (root translation at each takeoff, peak and landing; the default) or N full-pose keys")
    s.add_argument("-o", "--output", required=True, help="the sketch file to write (.json)")
    s.add_argument("--character", default="adult-male", help="the preset (or character file) to sketch for")
    s.add_argument("--flight", type=int, default=0, help="the first flight to sketch (0: the clip's first free fall)")
    s.add_argument("--flights", type=int, default=1, help="how many flights from it (a run: 2 or more)")
    s.add_argument("--frames", help="START:STOP clip frames instead of the window about the flights")
    s.add_argument("--fps", type=float, default=30.0, help="the sketch's frame rate (30)")
    s.add_argument("--scale", type=float, help="metres per file unit (default: detected)")
    s.add_argument("--max-frames", type=int, help="raise the limit on the clip's frames")
    s.set_defaults(func=cmd_sketch_from)

    s = sub.add_parser("clean", help="a captured clip (BVH) made physical: its contacts held, its flights free falls")
    s.add_argument("clip", help="a .bvh file")
    s.add_argument("-o", "--output", required=True, help="the cleaned clip to write (.bvh, the clip's skeleton and unit)")
    s.add_argument("--report", help="where to write the report (.json; default: the output's name with .json)")
    s.add_argument("--frames", help="START:STOP clip frames (default: the whole clip)")
    s.add_argument("--fps", type=float, default=30.0, help="the frame rate to solve and write at (30)")
    s.add_argument("--scale", type=float, help="metres per file unit (default: detected)")
    s.add_argument("--max-frames", type=int, help="raise the limit on the clip's frames")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_clean)

    s = sub.add_parser("examples", help="list the paper's examples (sketch files)")
    s.set_defaults(func=cmd_examples)

    s = sub.add_parser("export-character", help="write a character as MJCF or JSON")
    s.add_argument("source", help="preset, character file, or .bvh (character from its hierarchy)")
    s.add_argument("--format", choices=["mjcf", "json"], required=True)
    s.add_argument("-o", "--output")
    s.add_argument("--scale", type=float, help="metres per BVH unit (default: detected)")
    s.set_defaults(func=cmd_export)
    return p


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """Warnings as one line for a person: sketchmotion's own without the source location."""
    from .limits import LimitWarning
    text = f"sketchmotion: warning: {message}" if issubclass(category, LimitWarning) else \
        warnings.formatwarning(message, category, filename, lineno, line).rstrip()
    print(text, file=file or sys.stderr)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    warnings.showwarning = _show_warning
    try:
        return args.func(args)
    except (SketchmotionError, ValueError, OSError, LookupError, RuntimeError, NotImplementedError) as e:
        print(f"sketchmotion {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
