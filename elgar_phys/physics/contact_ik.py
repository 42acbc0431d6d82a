"""Warm start of the projection: the playing fingertip onto its contact point, the fingers that
would change the pitch off the strings, and the bow hair onto its string, frame by frame.

The joint solve (`elgar_phys.physics.refine`) couples every frame through its smoothness terms, so a
fingertip that must travel a few centimetres to its stop takes it many quasi-Newton steps. The
reach is a handful of damped least-squares (Levenberg–Marquardt) IK steps per frame on the left
arm and fingers, which are independent across frames: the Jacobian of the T playing tips comes
from three backward passes through the FK, and each frame solves a 3×3 system.

The wanted tip displacement is known only on stopped frames. Left at zero elsewhere, the
correction would switch on and off at every open string or rest, a jolt the jerk metric sees;
so short gaps are bridged by interpolating the displacement between the stopped frames around
them, and the ends of long ones fade it out.

The bow gets the same treatment on the right arm (`reach_bow`): a sample whose hair rests on
the wrong string sits between two costs that cancel (the played string pulls the hair over,
the neighbour it lies on pushes it off), and the joint solve leaves it there. The reach puts
the hair on the played string at the sample's own sounding point and contact point along the
hair, so the stroke is kept, tilted as little from the sample's as clearing the neighbours
allows (`elgar_phys.geometry.bow.nearest_bow_plane`, on the cross-section the performer plays in).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from elgar_phys.geometry import skeleton
from elgar_phys.geometry.bow import nearest_bow_plane
from elgar_phys.geometry.distance import point_segment_param_torch
from elgar_phys.motion.file import MODEL_DIM
from elgar_phys.physics.objective import LEFT_TIPS, FrameTargets, PhysicsObjective

# The fingers `lift_fingers` may raise, in the order of the fingertip rows (SMPL-X's: index,
# middle, pinky, ring); the thumb stays behind the neck.
LIFT_FINGERS: tuple[str, ...] = skeleton.FINGERS[:4]


def finger_joints(finger: str) -> tuple[str, ...]:
    """The left `finger`'s three joints, MCP to DIP."""
    return tuple(f"left_{finger}{k}" for k in (1, 2, 3))


# Joints the reach may turn: the left arm from the shoulder down, and the left fingers.
REACH_JOINTS: tuple[str, ...] = ("left_shoulder", "left_elbow", "left_wrist") + tuple(
    j for finger in LIFT_FINGERS for j in finger_joints(finger))
# Joints the bow reach may turn to carry the frog; the bow vector itself is set directly.
BOW_REACH_JOINTS: tuple[str, ...] = ("right_shoulder", "right_elbow", "right_wrist")


@dataclass(frozen=True)
class ReachConfig:
    iterations: int = 4  # Levenberg–Marquardt steps (the residual is ~0.1 µm after four)
    damping: float = 1e-4  # added to J Jᵀ (m²): keeps near-singular arms from jumping
    max_gap_frames: int = 15  # unstopped runs at most this long are bridged (0.5 s at 30 fps)
    fade_frames: int = 6  # ... longer ones fade the displacement out over this many frames
    bow: bool = True  # also the hair onto the played string (`reach_bow`)
    # The sample's sounding point, kept within this range from the bridge (m), and its contact
    # point along the hair, within this share of the hair from either end.
    sounding_range_m: tuple[float, float] = (0.015, 0.12)
    hair_margin: float = 0.05
    bow_clearance_m: float = 0.003  # the hair's least clearance to the other strings
    bow_dropout_frames: int = 4  # unbowed runs this short inside a passage keep a string
    lift: bool = True  # also lift the fingers that would change the pitch (`lift_fingers`)
    lift_margin_m: float = 0.001  # ... this much past the distance the objective asks of them


def reach_columns(device: torch.device | str = "cpu",
                  joints: tuple[str, ...] = REACH_JOINTS) -> torch.Tensor:
    """(309,) bool: the components of the model vector that belong to `joints`."""
    names = [skeleton.JOINT_NAMES[j] for j in skeleton.MODEL_JOINTS]
    cols = torch.zeros(MODEL_DIM, dtype=torch.bool, device=device)
    for name in joints:
        i = names.index(name)
        cols[6 * i:6 * i + 6] = True
    return cols


def bridge_gaps(values: np.ndarray, known: np.ndarray, max_gap: int, fade: int) -> np.ndarray:
    """(T, D) `values` on the `known` frames, continued over the others: runs of at most
    `max_gap` unknown frames between two known ones are interpolated linearly, other runs fade
    from their known neighbours to zero over `fade` frames."""
    values = np.asarray(values, dtype=np.float64)
    known = np.asarray(known, dtype=bool)
    out = np.where(known[:, None], values, 0.0)
    t = len(known)
    i = 0
    while i < t:
        if known[i]:
            i += 1
            continue
        j = i
        while j < t and not known[j]:
            j += 1
        left = i - 1 if i > 0 else None
        right = j if j < t else None
        n = j - i
        if left is not None and right is not None and n <= max_gap:
            w = np.arange(1, n + 1)[:, None] / (n + 1)
            out[i:j] = (1 - w) * values[left] + w * values[right]
        else:
            k = np.arange(1, n + 1)[:, None]
            if left is not None:
                out[i:j] += values[left] * np.clip(1 - k / (fade + 1), 0.0, 1.0)
            if right is not None:
                out[i:j] += values[right] * np.clip(1 - k[::-1] / (fade + 1), 0.0, 1.0)
        i = j
    return out


def reach_contacts(objective: PhysicsObjective, x: torch.Tensor, targets: FrameTargets,
                   config: ReachConfig | None = None) -> torch.Tensor:
    """(T, 309) model vectors with each stopped frame's playing fingertip on its contact point
    and the displacement carried over the gaps (`bridge_gaps`); other frames keep their pose."""
    config = config or ReachConfig()
    x = x.detach().clone()
    t = x.shape[0]
    stopped = targets.stopped.cpu().numpy()
    if t == 0 or not stopped.any() or config.iterations <= 0:
        return x
    # Over a gap, the tip of the nearest stopped frame carries the displacement.
    known = np.flatnonzero(stopped)
    frames = np.arange(t)
    after = np.searchsorted(known, frames).clip(0, len(known) - 1)
    before = (after - 1).clip(0)
    nearest = np.where(np.abs(frames - known[before]) <= np.abs(known[after] - frames),
                       known[before], known[after])
    play = targets.playing.cpu().numpy()[nearest]
    tip_row = torch.as_tensor(np.asarray(LEFT_TIPS)[play], device=x.device)
    rows = torch.arange(t, device=x.device)

    def tip(fk) -> torch.Tensor:
        return fk.fingertips[rows, tip_row]

    with torch.no_grad():
        start = tip(objective.fk(x)[0])
    shift = bridge_gaps((targets.contact - start).cpu().double().numpy(), stopped,
                        config.max_gap_frames, config.fade_frames)
    return _damped_ik(objective, x, tip, start + torch.as_tensor(shift, **_like(start)),
                      _moving(shift, x.device), reach_columns(x.device), config)


def reach_bow(objective: PhysicsObjective, x: torch.Tensor, targets: FrameTargets,
              config: ReachConfig | None = None) -> torch.Tensor:
    """(T, 309) model vectors with each bowed frame's hair on its played string (`bow_goals`):
    the frog carried there by the right arm, the bow vector set to the goal's direction; the
    changes are bridged over the unbowed frames as in `reach_contacts`."""
    config = config or ReachConfig()
    x = x.detach().clone()
    # A short unbowed run inside a passage (an f0 dropout) keeps the string of its nearer
    # neighbour: interpolating the frog and the bow vector separately across it gives poses
    # between two planes that can cut into the instrument. Longer runs are bridged: there the
    # sample's bow may be lifted far off, and a goal on a string would throw the arm across
    # (up to 0.4 m between two frames on a held-out piece, the head then in the cello).
    string = fill_short_gaps(targets.string.cpu().numpy(), config.bow_dropout_frames)
    if len(x) == 0 or not (string >= 0).any() or config.iterations <= 0:
        return x
    with torch.no_grad():
        fk, direction = objective.fk(x)
    frog, goal_dir = bow_goals(objective, fk.frog, direction, string, config)
    bowed = string >= 0
    gaps = dict(max_gap=config.max_gap_frames, fade=config.fade_frames)
    frog_shift = bridge_gaps(frog - fk.frog.cpu().double().numpy(), bowed, **gaps)
    dir_shift = bridge_gaps(goal_dir - direction.cpu().double().numpy(), bowed, **gaps)
    x = _damped_ik(objective, x, lambda f: f.frog,
                   fk.frog + torch.as_tensor(frog_shift, **_like(fk.frog)),
                   _moving(frog_shift, x.device), reach_columns(x.device, BOW_REACH_JOINTS),
                   config)
    new_dir = direction + torch.as_tensor(dir_shift, **_like(direction))
    x[:, -3:] = new_dir / new_dir.norm(dim=-1, keepdim=True)
    return x


def lift_fingers(objective: PhysicsObjective, x: torch.Tensor, targets: FrameTargets,
                 config: ReachConfig | None = None) -> torch.Tensor:
    """(T, 309) model vectors with every non-playing finger that would change the implied
    pitch (`PhysicsObjective.finger_guard`: on the played string nearer the bridge than the
    stop, or on another string) raised off the fingerboard, along the string plane's normal,
    until it keeps the distance the objective asks of it, by its own three joints.

    A sample's hand often lies with a lower finger down nearer the bridge than the stop that
    the contact reach puts the playing tip on, and the joint solve takes dozens of steps to
    lift it (the demo's guided sample: implied pitch 64 % after the contact reach, 91 % after
    40 steps; with the lift 99.5 % after one step). The lifts are bridged over short gaps as in
    `reach_contacts`, never on a frame where the finger plays."""
    config = config or ReachConfig()
    x = x.detach().clone()
    if len(x) == 0 or not bool(targets.stopped.any()) or config.iterations <= 0:
        return x
    n = len(LIFT_FINGERS)
    with torch.no_grad():
        tips = objective.fk(x)[0].fingertips[:, list(LEFT_TIPS)]  # (T, 5, 3)
        dist, need, guard = objective.finger_guard(tips[None], targets,
                                                   objective.other_tips(targets))
        dist, need, guard = dist[0, :, :n], need[0, :, :n], guard[0, :, :n]  # (T, n, 4)
        # Off the fingerboard: away from the player, whose side of the string plane the neck
        # is on.
        away = -torch.as_tensor(np.array(objective.geom.axis_front), **_like(tips))
        p = tips[:, :n, None, :]  # (T, n, 1, 3)
        u = point_segment_param_torch(p, objective.bridge, objective.nut)[..., None]
        rel = p - (objective.bridge + u * (objective.nut - objective.bridge))
        up = (rel * away).sum(-1)  # (T, n, 4): height over each string's line
        side_sq = (rel * rel).sum(-1) - up * up
        keep = need + config.lift_margin_m
        rise = torch.sqrt((keep * keep - side_sq).clamp_min(0.0)) - up
        rise = torch.where(guard & (dist < keep), rise.clamp_min(0.0), torch.zeros_like(rise))
        rise = rise.amax(-1)  # (T, n): the string asking most
    rise_np = rise.cpu().double().numpy()
    playing = targets.playing.cpu().numpy()
    shift = np.zeros((len(x), n, 3))
    for f in range(n):
        lifted = rise_np[:, f] > 0
        if lifted.any():
            bridged = bridge_gaps(rise_np[:, f:f + 1], lifted, config.max_gap_frames,
                                  config.fade_frames)[:, 0]
            shift[:, f] = np.where(playing == f, 0.0, bridged)[:, None] * away.cpu().numpy()
    if not shift.any():
        return x
    cols = torch.stack([reach_columns(x.device, finger_joints(finger)) for finger in LIFT_FINGERS])
    shift_t = torch.as_tensor(shift, **_like(tips))
    return _damped_ik(objective, x, lambda fk: fk.fingertips[:, list(LEFT_TIPS)[:n]],
                      tips[:, :n] + shift_t, shift_t.abs().sum(-1) > 0, cols, config)


def fill_short_gaps(string: np.ndarray, max_gap: int) -> np.ndarray:
    """(T,) `string` with each run of at most `max_gap` frames of −1 between two played
    frames given the string of the nearer one (the earlier on a tie)."""
    out = np.asarray(string).copy()
    played = np.flatnonzero(out >= 0)
    for a, b in zip(played[:-1], played[1:], strict=True):
        if 1 < b - a <= max_gap + 1:
            mid = (a + b) // 2
            out[a + 1:mid + 1] = out[a]
            out[mid + 1:b] = out[b]
    return out


def bow_goals(objective: PhysicsObjective, frog: torch.Tensor, direction: torch.Tensor,
              string: np.ndarray, config: ReachConfig) -> tuple[np.ndarray, np.ndarray]:
    """(frog (T, 3), unit bow direction (T, 3)) that put the hair of each bowed frame on its
    string (`nearest_bow_plane`), touching it at the frame's own sounding point and at its own
    distance from the frog along the hair; unbowed frames keep theirs."""
    geom = objective.geom
    F = frog.detach().cpu().double().numpy()
    d = direction.detach().cpu().double().numpy()
    s = np.asarray(string)
    length = objective.body.bow.length
    out_frog, out_dir = F.copy(), d.copy()
    bridge, nut = np.asarray(geom.bridge), np.asarray(geom.nut)
    lo, hi = config.sounding_range_m
    for i in np.flatnonzero(s >= 0):
        k = int(s[i])
        e = nut[k] - bridge[k]
        u, v = _line_closest(F[i], length * d[i], bridge[k], e)
        along = float(np.clip(u, config.hair_margin, 1.0 - config.hair_margin)) * length
        sounding = float(np.clip(v * np.linalg.norm(e), lo, hi))
        contact, plane_dir = nearest_bow_plane(geom, k, sounding, d[i], config.bow_clearance_m)
        out_frog[i] = contact - along * plane_dir
        out_dir[i] = plane_dir
    return out_frog, out_dir


def _line_closest(p: np.ndarray, dp: np.ndarray, q: np.ndarray, dq: np.ndarray
                  ) -> tuple[float, float]:
    """Parameters (u, v) of the closest points of lines p + u·dp and q + v·dq.

    The lines', not the segments' (`metrics.segment_segment_params`): a sample's hair that
    crosses the string past the bridge keeps its crossing along the hair, where the segments'
    clamp would slide it to the bridge's end (cello01's refined hair then went 6.6 mm into the
    cello where it stays clear)."""
    r = p - q
    a, b, c = dp @ dp, dp @ dq, dq @ dq
    f, g = dp @ r, dq @ r
    den = a * c - b * b
    if den <= 1e-12 * a * c:  # parallel: any point of p's line
        return 0.5, float(g / c)
    return float((b * g - c * f) / den), float((a * g - b * f) / den)


def _like(t: torch.Tensor) -> dict:
    return dict(dtype=t.dtype, device=t.device)


def _moving(shift: np.ndarray, device: torch.device) -> torch.Tensor:
    return torch.as_tensor(np.abs(shift).sum(1) > 0, device=device)


def _damped_ik(objective: PhysicsObjective, x: torch.Tensor, point, goal: torch.Tensor,
               moving: torch.Tensor, cols: torch.Tensor, config: ReachConfig) -> torch.Tensor:
    """Levenberg–Marquardt steps moving `point(fk)` (T, 3) of the `moving` (T,) frames to
    `goal` (T, 3) through the model-vector components `cols` (309,); the other frames keep
    their pose. Several points at once: (T, P, 3), (T, P, 3), (T, P) and (P, 309), each point
    turned by its own columns, which must not overlap (the three backward passes then give
    every point's Jacobian at once)."""
    points = point
    if goal.dim() == 2:
        goal, moving, cols = goal[:, None], moving[:, None], cols[None]

        def points(fk):
            return point(fk)[:, None]
    goal = goal.detach()
    cols = cols.to(x.dtype)
    eye = torch.eye(3, dtype=x.dtype, device=x.device)
    for _ in range(config.iterations):
        xr = x.detach().requires_grad_(True)
        fk, _ = objective.fk(xr)
        p = points(fk)  # (T, P, 3)
        residual = (goal - p).detach() * moving[..., None]
        grads = [torch.autograd.grad(p[..., k].sum(), xr, retain_graph=k < 2)[0]
                 for k in range(3)]
        jac = torch.stack(grads, 1)[:, None] * cols[None, :, None]  # (T, P, 3, 309)
        lhs = jac @ jac.transpose(-1, -2) + config.damping * eye
        step = jac.transpose(-1, -2) @ torch.linalg.solve(lhs, residual[..., None])
        x = x + step[..., 0].sum(1)
    return x.detach()
