"""IK from mass points and the transition-pose editor."""
import numpy as np
import pytest

from pose_prior import PosePrior, PoseStore
from sketchmotion.detect import detect
from sketchmotion.ik import solve_mass_point_ik
from sketchmotion.posing import TransitionEditor
from sketchmotion.transitions import support_contacts, transitions
from test_transitions_prior import ballistic_jump

SHIFT = np.array([[0, -0.03, 0], [0.03, -0.02, 0], [0.0, 0.05, 0.0]])   # crouch, lean, arms up


def _frame(x):
    return np.stack([x, [0, 1, 0], np.cross(x, [0, 1, 0])])


def test_ik_meets_mass_points_within_1cm_on_every_deepmimic_transition():
    pytest.importorskip("pybullet_data", reason="pybullet (DeepMimic clips) is not installed")
    from sketchmotion.io.deepmimic import clip_paths, load_deepmimic
    count = 0
    for name in ("jump", "spin", "backflip", "kick", "spinkick", "run", "cartwheel"):
        m = load_deepmimic(clip_paths()[name])
        det = detect(m)
        for tr in transitions(m, det):
            for k, t in enumerate((tr.takeoff, tr.landing)):
                sup = [(c.body, np.array(c.local_point)) for c in support_contacts(det, t)]
                res = solve_mass_point_ik(m.character, tr.mass_points[k] + SHIFT, tr.support[k], _frame(tr.heading[k]),
                                          m.q[t], support_points=sup)
                assert res.mass_point_error < 0.01, (name, t, res)
                assert res.support_error < 0.005
                count += 1
    assert count >= 20


def test_editor_moves_points_and_accepts_into_the_store(tmp_path):
    m = ballistic_jump()
    det = detect(m, ground=0.0)
    (tr,) = transitions(m, det)
    store = PoseStore(tmp_path / "p.sqlite")
    prior = PosePrior(store)
    ed = TransitionEditor(m, det, tr, prior)
    assert ed.suggestion is None                                  # an empty prior suggests nothing
    np.testing.assert_allclose(ed.mass_points("takeoff"), tr.mass_points[0], atol=1e-9)
    before = ed.mass_points("takeoff")
    res = ed.move_mass_point("takeoff", "arms", [0.1, 0.15, 0.0])  # arms forward and up
    after = ed.mass_points("takeoff")
    assert res.mass_point_error < 0.01 and res.support_error < 0.005
    np.testing.assert_allclose(after[2] - before[2], [0.1, 0.15, 0.0], atol=0.01)
    np.testing.assert_allclose(after[:2], before[:2], atol=0.01)      # the other two stay put
    shoulder = m.character.q_start[m.character.body_index("l_upper_arm")]
    assert not np.allclose(ed.poses[0][shoulder:shoulder + 4], m.q[tr.takeoff][shoulder:shoulder + 4], atol=0.05)
    i = ed.accept()
    assert store.counts() == {"user": 1} and len(prior) == 1
    ex = store.get(i)
    np.testing.assert_allclose(ex.mass_points[0], after, atol=1e-9)
    ed2 = TransitionEditor(m, det, tr, prior)                     # now the prior suggests the accepted pose
    assert ed2.suggestion.neighbours == (i,)
    np.testing.assert_allclose(ed2.targets[0], after, atol=1e-9)
    with pytest.raises(ValueError):
        ed.set_pose("takeoff", np.zeros(3))
    with pytest.raises(ValueError):
        ed.set_similarity(-1)
    store.close()
