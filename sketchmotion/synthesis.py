"""End to end (paper, figure 2): sketch -> detection -> transition poses -> problem -> solve.

:func:`synthesize` is the one call a script or notebook needs; the CLI's ``synthesize`` command
wraps it and writes the files.
"""
from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np

from .detect import DetectionError, DetectOptions, Detection, detect
from .errors import CharacterError, SketchError
from .limits import SKETCH_FRAMES_MAX, check_frames, total_mass_problem, warn_sketch_size
from .motion import Motion, Sketch, load_sketch
from .problem import build_problem
from .problem.build import check_weights
from .problem.initial import crouch_start, with_transition_poses
from .solve import Solution, SolveOptions, options_type, solve


def resolve_sketch(sketch, max_frames: int | None = None) -> Sketch:
    """A :class:`Sketch` from a Sketch, an example's name or a sketch file path; more than
    ``max_frames`` frames (default :data:`~sketchmotion.limits.SKETCH_FRAMES_MAX`) are refused."""
    if isinstance(sketch, Sketch):
        try:
            check_frames(sketch.n_frames, max_frames, SKETCH_FRAMES_MAX, f"sketch {sketch.name!r}", "max_frames")
        except ValueError as e:
            raise SketchError(str(e)) from None
        warn_sketch_size(sketch.n_frames, f"sketch {sketch.name!r}")
        return sketch
    if isinstance(sketch, (str, os.PathLike)):
        from .examples import example_names, example_path
        if str(sketch) in example_names():
            return load_sketch(example_path(str(sketch)), max_frames)
        if Path(sketch).exists():
            return load_sketch(sketch, max_frames)
        raise SketchError(f"{sketch!s}: neither a sketch file nor an example ({', '.join(example_names())})")
    raise TypeError(f"sketch must be a Sketch, an example name or a path, got {type(sketch).__name__}")


def sketch_contacts(sk: Sketch, options: DetectOptions | None = None) -> tuple[Motion, Detection]:
    """The sketch's dense motion and its detected contacts and stages (the floor at y = 0), as
    :func:`synthesize` sees them, with ``options`` (the sketch's parts unless they name others);
    SketchError when nothing touches the floor."""
    motion = sk.interpolate()
    options = options or DetectOptions()
    if not isinstance(options, DetectOptions):
        raise TypeError(f"detection must be DetectOptions, got {type(options).__name__}")
    try:
        detection = detect(motion, ground=0.0, keys=[k.frame for k in sk.keyframes], **options.arguments(sk.parts))
    except DetectionError as e:
        raise SketchError(f"sketch {sk.name!r}: {e}") from None
    if not any(c.support for c in detection.contacts):
        raise SketchError("the sketch has no contact with the ground (y = 0), so no stage to push off from: "
                          "check 'parts' and that the feet touch the floor in the keyframes")
    return motion, detection


def suggest_transition_poses(motion: Motion, detection, prior, used: list | None = None) -> dict[int, np.ndarray]:
    """Takeoff and landing poses of every transition: the prior's mass points (section 5.1),
    reached by IK with the supporting contacts held; frame -> pose. ``used`` collects, per
    transition, the prior's examples behind the suggestion (ids, similarity weights) and, per
    pose that keeps the sketch's, why (:func:`~sketchmotion.posing.prior_fallback`,
    :func:`~sketchmotion.posing.beyond_reach`)."""
    from .posing import POSE_INDEX, POSES, TransitionEditor, apply_suggestions, beyond_reach
    from .transitions import transitions
    out = {}
    editors = [TransitionEditor(motion, detection, tr, prior) for tr in transitions(motion, detection)]
    # a transition the prior has nothing similar for keeps the sketch's poses (no transition terms)
    requests = [(ed, pose) for ed in editors if ed.suggestion is not None for pose in POSES]
    posed = dict(zip(requests, apply_suggestions(requests)))
    for (ed, pose), res in posed.items():
        why = beyond_reach(res.mass_point_error)
        if why is None:
            out[ed.frames[POSE_INDEX[pose]]] = res.q
        else:                    # a pose the supports cannot take keeps the sketch's there
            ed.fallback[pose] = why
    for ed in editors:
        if used is not None and (ed.suggestion is not None or ed.fallback):
            entry = {"takeoff": ed.frames[0], "landing": ed.frames[1]}
            if ed.suggestion is not None:
                # ik_mm: how close IK brings the mass points to the suggestion's (rescaled to this
                # character by equation 7): within its reach when small
                entry.update(examples=[int(i) for i in ed.suggestion.neighbours],
                             weights=[round(float(w), 4) for w in ed.suggestion.weights],
                             ik_mm={pose: round(1000 * posed[(ed, pose)].mass_point_error, 2) for pose in POSES})
            if ed.fallback:
                entry["fallback"] = {pose: f"the sketch's pose: {why}" for pose, why in ed.fallback.items()}
            used.append(entry)
    return out


def synthesize(sketch, character=None, *, backend: str = "torch", prior="default", use_prior: bool = True,
               transition_poses=None,
               weights: dict | None = None, shape: str = "soft", options: SolveOptions | None = None,
               warm_start: Solution | None = None, start: str = "crouch", progress: bool = True,
               callback=None, segment_speed=None, rigid_spin: bool = True, max_reaction: float | None = None,
               max_frames: int | None = None, detection: DetectOptions | None = None,
               stage_durations: dict | None = None) -> Solution:
    """Synthesize a physically plausible motion from ``sketch`` (a Sketch, example name or file).

    ``character`` (a Character, preset name or character file) overrides the sketch's, the root's
    translation keys scaled to its stance (:func:`~sketchmotion.retarget.retarget_sketch`);
    ``prior`` is a PosePrior, 'default' (the user's store, seeded from the DeepMimic clips), an
    existing store file's path or None; ``use_prior=False`` (or prior=None) means no
    transition poses unless given; the examples used are in ``report.prior_examples``; ``transition_poses``
    (frame -> pose) replaces the prior's suggestions; ``warm_start`` (a previous Solution of the
    same sketch) starts from its motion and continuation state, and keeps its transition poses
    when the stages are unchanged (pass ``transition_poses`` to override). Without one, ``start``
    is 'crouch' (the sketch with the countermovement and landing crouches a jump needs,
    :func:`~sketchmotion.problem.initial.crouch_start`, and the transition poses blended in) or
    'sketch' (the sketch as it is, with the transition poses blended in). ``options`` tune the solver
    (SolveOptions for torch, :class:`~sketchmotion.solve.casadi_solver.IpoptOptions` for casadi); a
    ``callback(info)`` sees every iteration and may stop the solve by returning True.
    ``max_frames`` raises the limit on the sketch's frames
    (:data:`~sketchmotion.limits.SKETCH_FRAMES_MAX`; longer than
    :data:`~sketchmotion.limits.SKETCH_FRAMES_WARN` warns with the estimated memory and time).
    ``segment_speed`` (rad/s) bounds how fast each body turns between frames (default: the
    sketch's :attr:`~sketchmotion.Sketch.segment_speed`, None in most: no bound;
    :func:`~sketchmotion.problem.build.segment_rotation_term`); ``rigid_spin=False`` drops the
    flights' rigid reading of L (:class:`~sketchmotion.problem.terms.FlightSpin`). ``max_reaction``
    (body weights; None: no bound) bounds how hard each constrained stage's support pushes
    between two intervals, soft at ``weights['reaction']`` (0: hard;
    :class:`~sketchmotion.problem.terms.SupportForce`). The motion's
    between-frames figures are in ``Solution.quality()['between_frames']``. ``detection``
    (:class:`~sketchmotion.detect.DetectOptions`) sets the contact detection: its tolerance
    ``e``, minimal frames ``n`` and ``parts`` (default: the sketch's). ``stage_durations``
    ({stage index: seconds}) stretches or shrinks the detected stages before the solve
    (:func:`~sketchmotion.retime.retime_sketch`); the retimed sketch is ``Solution.sketch``."""
    kind = options_type(backend)
    if start not in ("crouch", "sketch"):
        raise ValueError(f"start must be 'crouch' or 'sketch', got {start!r}")
    check_weights(weights)
    if prior is not None and use_prior:
        _check_prior(prior)
    if options is not None and not isinstance(options, kind):
        raise TypeError(f"options for the {backend} backend must be {kind.__name__}, got {type(options).__name__}")
    sk = resolve_sketch(sketch, max_frames)
    if character is not None:
        from .character import resolve_character
        from .retarget import retarget_sketch
        sk = retarget_sketch(sk, _weighed(resolve_character(character)))
    _weighed(sk.character)
    if stage_durations:
        from .retime import retime_sketch
        sk = retime_sketch(sk, sketch_contacts(sk, detection)[1], stage_durations)
    if sk.n_frames < 4:
        raise SketchError(f"a sketch needs at least 4 frames to synthesize, got {sk.n_frames}")
    motion, found = sketch_contacts(sk, detection)
    return _synthesize_found(sk, motion, found, backend=backend, prior=prior, use_prior=use_prior,
                             transition_poses=transition_poses, weights=weights, shape=shape, options=options,
                             warm_start=warm_start, start=start, progress=progress, callback=callback,
                             segment_speed=sk.segment_speed if segment_speed is None else segment_speed,
                             rigid_spin=rigid_spin, max_reaction=max_reaction)


def _synthesize_found(sk, motion, found, *, backend, prior, use_prior, transition_poses, weights, shape, options,
                      warm_start, start, progress, callback, segment_speed, rigid_spin, max_reaction=None,
                      iterate_warm=False):
    """:func:`synthesize` from the sketch's detected contacts ``found`` on: transition poses,
    the problem, the solve. ``iterate_warm``: a warm start runs the solver's whole schedule
    (a new constraint to meet), not one step and the projection (a small edit)."""
    used: list = []
    if (transition_poses is None and warm_start is not None and warm_start.transition_poses
            and _same_transitions(warm_start.detection, found)):
        # an edit of the same motion: keep the poses the previous solve was given (no new IK)
        transition_poses, used = dict(warm_start.transition_poses), list(warm_start.report.prior_examples)
    elif transition_poses is None and prior is not None and use_prior:
        transition_poses = suggest_transition_poses(motion, found, resolve_prior(prior), used)
    pb = build_problem(sk, found, weights=weights, shape=shape, transition_poses=transition_poses,
                       segment_speed=segment_speed, rigid_spin=rigid_spin, max_reaction=max_reaction)
    if warm_start is None:
        q0 = crouch_start(pb) if start == "crouch" else with_transition_poses(pb, pb.q_sketch)
        p0 = state = None
    elif warm_start.motion.q.shape != pb.q_sketch.shape or len(warm_start.params) != pb.n_params:
        raise ValueError("warm_start is a solution of a different problem (frames, DOFs or stages differ)")
    else:
        q0, p0, state = warm_start.motion.q, warm_start.params, warm_start.state
    if backend == "torch":
        # a warm start refines a nearby solution: one step with the resumed multipliers, then the
        # projection (broad jump, peak key +3 cm: objective 31.43 after 1 step, 31.38 after 5,
        # 31.11 solved cold; 2.0 s against 4.1 s and 22 s)
        opt = options or (SolveOptions(max_iterations=1) if warm_start is not None and not iterate_warm
                          else SolveOptions())
        options = replace(opt, progress=progress and opt.progress, callback=callback or opt.callback)
    q, params, report, state = solve(pb, backend, q0, p0, options, multipliers=state if backend == "torch" else None)
    report.prior_examples = used
    out = Motion(pb.character, q, pb.fps, sk.name or "synthesized")
    return Solution(out, pb, params, report, state=state, detection=found, transition_poses=transition_poses,
                    sketch=sk)


def refine(solution: Solution, keyframes, *, hard: bool = True, options: SolveOptions | None = None,
           progress: bool = True, callback=None) -> Solution:
    """Incremental synthesis (the paper's karate kick): ``solution``'s sketch with ``keyframes``
    added (a Keyframe or a list; values merged into a key already at that frame, the new ones
    winning; a DOF the sketch did not key is held at its sketch values at the keyframes before
    and after the new key, so the edit is local), solved again enforcing the first pass's
    constraints (its detected contacts and stages, its transition poses) plus the new keys
    (``hard``: as constraints, the default; else as the sketch's soft keys), warm-started from
    the first pass, with the default weights and solver options. SketchError for a key outside
    the sketch or naming a DOF the character lacks; ValueError for a solution without its
    sketch."""
    from .motion import Keyframe
    if not isinstance(solution, Solution) or solution.sketch is None or solution.detection is None:
        raise ValueError("refine needs a Solution from synthesize (it carries the sketch and its detection)")
    keys = [keyframes] if isinstance(keyframes, Keyframe) else list(keyframes)
    if not keys or not all(isinstance(k, Keyframe) for k in keys):
        raise TypeError("keyframes must be a Keyframe or a non-empty list of them")
    sk = solution.sketch
    try:                 # the sketch's own checks: frames in range, the character's DOFs, values
        keys = list(Sketch(sk.character, sk.n_frames, sk.fps, tuple(keys)).keyframes)
    except SketchError as e:
        raise SketchError(f"refine sketch {sk.name!r}: {e}") from None
    merged = {k.frame: k for k in sk.keyframes}
    # a DOF keyed once is held over the whole sketch: a new key's DOFs that the sketch does not
    # key are held at the sketch's values at the keys before and after it, so the edit stays local
    q = sk.interpolate().q
    ch = sk.character
    keyed = {n for k in sk.keyframes for n in k.values}
    frames = sorted(merged)
    extra: dict[int, dict] = {}
    for k in keys:
        before = max([f for f in frames if f < k.frame], default=0)
        after = min([f for f in frames if f > k.frame], default=sk.n_frames - 1)
        for name in set(k.values) - keyed:
            for f in {before, after} - {k.frame}:
                if name.endswith(":quat"):
                    s = ch.dof_index(f"{name[:-5]}:qw")
                    extra.setdefault(f, {})[name] = tuple(float(x) for x in q[f, s:s + 4])
                else:
                    extra.setdefault(f, {})[name] = float(q[f, ch.dof_index(name)])
    for f, values in extra.items():
        old = merged.get(f)
        merged[f] = Keyframe(f, {**values, **(old.values if old else {})}, old.hard if old else False)
    for k in keys:
        old = merged.get(k.frame)
        merged[k.frame] = Keyframe(k.frame, {**(old.values if old else {}), **k.values},
                                   hard=hard or bool(old and old.hard))
    new = Sketch(sk.character, sk.n_frames, sk.fps, tuple(merged.values()), sk.name, sk.parts, sk.character_ref,
                 sk.segment_speed)
    return _synthesize_found(new, new.interpolate(), solution.detection, backend="torch", prior=None, use_prior=False,
                             transition_poses=solution.transition_poses, weights=None, shape="soft", options=options,
                             warm_start=solution, start="sketch", progress=progress, callback=callback,
                             segment_speed=new.segment_speed, rigid_spin=True, iterate_warm=True)


def _weighed(ch):
    """``ch``, or a CharacterError when its total mass is outside the bounds of a character."""
    problem = total_mass_problem(ch.total_mass)
    if problem:
        raise CharacterError(f"character {ch.name!r}: {problem}")
    return ch


def _check_prior(prior) -> None:
    """ValueError / TypeError unless ``prior`` is a PosePrior, 'default' or an existing store file's path."""
    if isinstance(prior, str) and prior == "default":
        return
    if isinstance(prior, (str, os.PathLike)):
        if not Path(prior).is_file():
            raise ValueError(f"prior {str(prior)!r}: no such store file (give a PosePrior, 'default', "
                             "a store's path or None)")
    elif not callable(getattr(prior, "suggest", None)):
        raise TypeError(f"prior must be a PosePrior, 'default', a store's path or None, got {type(prior).__name__}")


def resolve_prior(prior):
    """The PosePrior that ``prior`` names: a PosePrior, 'default' or a store file's path
    (ValueError / TypeError for anything else)."""
    _check_prior(prior)
    from .prior import default_prior
    if isinstance(prior, str) and prior == "default":
        return default_prior()
    return default_prior(prior) if isinstance(prior, (str, os.PathLike)) else prior


def _same_transitions(a, b) -> bool:
    """Whether two detections have the same stages (kinds and frames)."""
    return a is not None and [(s.kind, s.first, s.last) for s in a.stages] == [(s.kind, s.first, s.last) for s in b.stages]
