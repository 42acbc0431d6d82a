"""The projection's warm start: playing fingertips onto their contact points, gaps bridged."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from elgar_phys.audio.targets import targets_for_motion, targets_from_f0
from elgar_phys.motion.file import Motion, to_model_vector
from elgar_phys.physics.contact_ik import (
    BOW_REACH_JOINTS,
    LIFT_FINGERS,
    ReachConfig,
    bridge_gaps,
    fill_short_gaps,
    finger_joints,
    lift_fingers,
    reach_bow,
    reach_columns,
    reach_contacts,
)
from elgar_phys.physics.objective import LEFT_TIPS, PhysicsObjective


@pytest.fixture(scope="module")
def clean() -> Motion:
    from elgar_phys.motion.file import demo_motion_path, load_motion

    return load_motion(demo_motion_path())


def test_short_gaps_are_interpolated_and_long_ones_fade():
    values = np.zeros((14, 1))
    known = np.zeros(14, dtype=bool)
    known[[0, 4, 13]] = True
    values[[0, 4, 13], 0] = [1.0, 5.0, 2.0]
    out = bridge_gaps(values, known, max_gap=3, fade=2)[:, 0]
    np.testing.assert_allclose(out[:5], [1, 2, 3, 4, 5])  # a gap of 3 is bridged
    # A gap of 8: 5 fades out over two frames, 2 fades in over the last two.
    np.testing.assert_allclose(out[5:13], [5 * 2 / 3, 5 / 3, 0, 0, 0, 0, 2 / 3, 4 / 3])
    assert out[13] == 2.0


def test_gaps_at_the_ends_fade():
    known = np.array([False, False, True, False])
    out = bridge_gaps(np.full((4, 1), 3.0), known, max_gap=10, fade=1)[:, 0]
    np.testing.assert_allclose(out, [0.0, 1.5, 3.0, 1.5])


def test_columns_are_the_left_arm_and_fingers():
    cols = reach_columns()
    assert int(cols.sum()) == 6 * (3 + 12)
    assert not cols[-3:].any()  # never the bow


def test_tips_reach_a_semitone_higher(clean):
    """Every stopped note a semitone up: the playing tips land on the new contact points, the
    right arm, the bow and the body do not move, and the unstopped frames move continuously."""
    f0 = targets_for_motion(clean).f0_hz * 2.0 ** (1.0 / 12.0)
    targets = targets_from_f0(f0)
    objective = PhysicsObjective.for_motion(clean, dtype=torch.float64)
    x = to_model_vector(clean).double()
    tg = objective.frame_targets(targets, reference=x)
    assert tg.stopped.sum() > 10
    out = reach_contacts(objective, x, tg, ReachConfig())
    fk, _ = objective.fk(out)
    rows = torch.arange(len(x))
    tips = fk.fingertips[rows, torch.as_tensor(LEFT_TIPS)[tg.playing.clamp_min(0)]]
    miss = (tips - tg.contact).norm(dim=-1)[tg.stopped]
    fk0, _ = objective.fk(x)
    before = (fk0.fingertips[rows, torch.as_tensor(LEFT_TIPS)[tg.playing.clamp_min(0)]]
              - tg.contact).norm(dim=-1)[tg.stopped]
    assert before.mean() > 5e-3 and miss.max() < 1e-4, (before.mean(), miss.max())
    changed = (out - x).abs() > 1e-12
    assert not changed[:, ~reach_columns()].any()
    # No frame's pose jumps more than the stopped frames' own motion asks for.
    step = (out[1:] - out[:-1]).abs().max()
    assert step < (x[1:] - x[:-1]).abs().max() + 0.2


def test_fingers_that_would_change_the_pitch_are_lifted(clean):
    """Every stopped note a whole tone down, the playing tips reached there: fingers the
    pitch rule guards (`finger_guard`) are raised clear by their own joints, the playing tips
    stay on their contact points, and nothing else moves."""
    f0 = targets_for_motion(clean).f0_hz * 2.0 ** (-2.0 / 12.0)
    objective = PhysicsObjective.for_motion(clean, dtype=torch.float64)
    x = to_model_vector(clean).double()
    tg = objective.frame_targets(targets_from_f0(f0), reference=x)
    reached = reach_contacts(objective, x, tg)
    rows = torch.arange(len(x))
    play = torch.as_tensor(LEFT_TIPS)[tg.playing.clamp_min(0)]

    def too_near(v: torch.Tensor) -> torch.Tensor:
        tips = objective.fk(v)[0].fingertips[:, list(LEFT_TIPS)]
        dist, need, guard = objective.finger_guard(tips[None], tg, objective.other_tips(tg))
        return (guard & (dist < need - 1e-4))[0, :, :4].any(-1)  # (T, 4 fingers)

    before = too_near(reached)
    assert before.sum() > 30 and before.any(0).all(), before.sum(0)  # every finger has work
    out = lift_fingers(objective, reached, tg, ReachConfig())
    assert not too_near(out).any()
    tip_moved = (objective.fk(out)[0].fingertips[rows, play]
                 - objective.fk(reached)[0].fingertips[rows, play]).norm(dim=-1)
    assert tip_moved[tg.stopped].max() < 1e-9
    fingers = reach_columns(joints=tuple(j for f in LIFT_FINGERS for j in finger_joints(f)))
    changed = (out - reached).abs() > 1e-12
    assert changed[:, fingers].any() and not changed[:, ~fingers].any()


def _hair_to_strings(objective: PhysicsObjective, x: torch.Tensor) -> torch.Tensor:
    """(T, 4) m: signed distance of the hair line to each string's axis (bow side > 0)."""
    fk, _ = objective.fk(x)
    return objective.bow_side_distance(fk.frog, fk.tip)


@pytest.mark.parametrize("crossing", [False, True])
def test_bow_reach_puts_the_hair_on_the_played_string(clean, crossing):
    """On its own strings the demo's bow hardly moves; sent one string over on every bowed
    frame, the hair lands on the new string clear of the others, through the right arm and the
    bow vector alone."""
    objective = PhysicsObjective.for_motion(clean, dtype=torch.float64)
    x = to_model_vector(clean).double()
    tg = objective.frame_targets(targets_for_motion(clean), reference=x)
    if crossing:
        tg.string = torch.where(tg.string < 0, tg.string,
                                torch.where(tg.string < 3, tg.string + 1, tg.string - 1))
    bowed = tg.string >= 0
    assert bowed.float().mean() > 0.5
    config = ReachConfig()
    out = reach_bow(objective, x, tg, config)
    rows = torch.arange(len(x))
    side = _hair_to_strings(objective, out)
    radius = objective.string_r[tg.string.clamp_min(0)]
    touch = (side[rows, tg.string.clamp_min(0)] - radius).abs()[bowed]
    assert touch.max() < 3e-4, touch.max()
    others = side.clone()
    others[rows, tg.string.clamp_min(0)] = np.inf
    clearance = (others - objective.string_r).min(1).values[bowed]
    assert clearance.min() > config.bow_clearance_m - 5e-4, clearance.min()
    fk0, _ = objective.fk(x)
    fk1, _ = objective.fk(out)
    frog_moved = (fk1.frog - fk0.frog).norm(dim=-1)[bowed]
    if not crossing:
        assert frog_moved.median() < 2e-3, frog_moved.median()
    else:
        assert frog_moved.median() > 5e-3
    changed = ((out - x).abs() > 1e-12).any(0)
    allowed = reach_columns(joints=BOW_REACH_JOINTS)
    allowed[-3:] = True
    assert not changed[~allowed].any()


def test_short_bowing_gaps_take_the_nearer_string():
    s = np.array([2, -1, -1, -1, 1, -1, -1, -1, -1, -1, 0, -1])
    np.testing.assert_array_equal(fill_short_gaps(s, 3), [2, 2, 2, 1, 1, -1, -1, -1, -1, -1, 0,
                                                           -1])
