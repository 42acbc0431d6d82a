"""Refinement: project a motion onto the playing and physics constraints, and guide sampling.

`refine_motion` starts from the playing fingertips moved onto their contact points
(`physics.contact_ik`), then optimises the 6D joint rotations and the bow vector of every frame at
once (L-BFGS or Adam) against `elgar_phys.physics.objective.PhysicsObjective`, with the unrefined
motion as reference, until the check's thresholds hold or the step budget ends. `guidance_fn`
turns the same objective into the gradient callable that `Diffusion.ddim_sample(x0_guidance=...)`
steps x̂0 against.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from elgar_phys.audio.targets import (
    PlayingTargets,
    targets_for_motion,
    targets_from_f0,
    targets_window,
)
from elgar_phys.check import metrics
from elgar_phys.check.measure import CheckConfig, CheckReport, Thresholds, check_motion
from elgar_phys.geometry import skeleton
from elgar_phys.geometry.rotations import matrix_to_axis_angle, rot6d_to_matrix
from elgar_phys.motion.file import MODEL_DIM, Motion, MotionError, to_model_vector
from elgar_phys.motion.positions import motion_positions
from elgar_phys.physics.contact_ik import ReachConfig, lift_fingers, reach_bow, reach_contacts
from elgar_phys.physics.objective import (
    BODY_JOINTS_AWAY_FROM_HANDS,
    NUM_MODEL_JOINTS,
    FrameTargets,
    ObjectiveConfig,
    PhysicsObjective,
)


def _pair_classes_but(*excluded: str) -> tuple[str, ...]:
    from elgar_phys.scene.queries import PAIR_CLASSES  # imports the meshes: not at start-up

    return tuple(c for c in PAIR_CLASSES if c not in excluded)


@dataclass(frozen=True)
class RepairConfig:
    """Re-posing of short runs of frames that stay deep inside after a round of the solve.

    A few frames of a generated motion can put an elbow through the cello or a palm through the
    neck (held-out clip 1: 8 frames, 10 mm deep after 240 steps). The contact holds the
    fingertip on its string, the reference holds the arm where it was, and no gradient step
    leaves that minimum. Such a run (frames deeper than `depth_mm` in any body-instrument
    class at two checks in a row, widened by `pad`, at most `max_run` frames before widening)
    is replaced, in the solution and in the reference alike, by the straight blend of the model
    vectors of the frames just outside it where that blend is shallower, and the solve goes on
    from there.
    """

    depth_mm: float = 4.0
    max_run: int = 15
    pad: int = 2
    times: int = 2  # repairs per solve at most
    # Every pair class but these: fingers on a neighbour string are the finger lift's job
    # (physics.contact_ik), the floor and the chair the legs': none is a glitch of the whole arm.
    classes: tuple[str, ...] = field(default_factory=lambda: _pair_classes_but(
        "fingers-other_strings", "feet-floor", "body-chair"))


def deep_depth_mm(report: CheckReport, config: RepairConfig) -> np.ndarray:
    """(T,) deepest penetration per frame over the classes a repair acts on (0: none)."""
    depth = [np.asarray(report.series[f"depth_mm/{c}"]) for c in config.classes
             if f"depth_mm/{c}" in report.series]
    return np.max(depth, axis=0) if depth else np.zeros(report.num_frames)


def deep_runs(report: CheckReport, config: RepairConfig,
              previous: CheckReport | None = None) -> list[tuple[int, int]]:
    """Frame runs [start, stop) to re-pose (see `RepairConfig`), from a check's depth series;
    with `previous`, only frames that were deep there too (stuck, not on their way out)."""
    deep = deep_depth_mm(report, config) > config.depth_mm
    if previous is not None:
        deep &= deep_depth_mm(previous, config) > config.depth_mm
    runs = []
    for a, b in metrics.frame_runs(deep):
        if b - a <= config.max_run:
            runs.append((max(0, a - config.pad), min(len(deep), b + config.pad)))
    merged: list[tuple[int, int]] = []
    for a, b in runs:  # widened runs can touch
        if merged and a <= merged[-1][1]:
            merged[-1] = (merged[-1][0], b)
        else:
            merged.append((a, b))
    return [(a, b) for a, b in merged if not (a == 0 and b == len(deep))]


def blend_runs(x: torch.Tensor, runs: Sequence[tuple[int, int]]) -> torch.Tensor:
    """(T, D) `x` with each run [a, b) replaced by the linear blend of rows a - 1 and b (the
    one that exists, at either end of the clip)."""
    y = x.detach().clone()
    last = len(x) - 1
    for a, b in runs:
        left, right = a - 1, b
        if left < 0:
            y[a:b] = x[right]
        elif right > last:
            y[a:b] = x[left]
        else:
            w = (torch.arange(1, b - a + 1, dtype=x.dtype, device=x.device) / (b - a + 1))[:, None]
            y[a:b] = (1 - w) * x[left] + w * x[right]
    return y


@dataclass(frozen=True)
class RefineConfig:
    """Solver settings. The check runs every `check_every` steps (without MuJoCo: the chair is
    not moved) and the solve stops once it passes `thresholds` (the refinement's,
    `Thresholds.refined`) after `min_steps`. `device` ("cpu", "cuda", "cuda:N") holds the
    solve: the torch FK and objective, their warp queries, and the warp queries of those
    checks (`check.device` is set to it)."""

    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)
    steps: int = 300
    min_steps: int = 40
    optimizer: str = "lbfgs"  # or "adam"
    lr: float = 1e-3  # Adam's
    check_every: int = 20
    # In linear SDF mode, the last rounds of the budget (rounds of `check_every` steps) query
    # the meshes exactly: where tangent planes flip between faces (the fingerboard's edges, a
    # thumb crossing the neck) the planes leave a part inside; a motion that passes earlier
    # never pays for it (held-out clip 3: a thumb 14.2 mm in the neck, 0.0 mm with it).
    exact_rounds: int = 1
    stop_when_passing: bool = True
    # Passing also asks that jerk (all joints) grow at most this much over the input's, taken
    # as at least 1 m/s³ so that a still motion can pass (None: jerk is not asked about). The
    # finger lift and the contact reach jolt the hands, and the acceleration term needs steps
    # to smooth them: the shared real sample met the thresholds at 260 steps with jerk +16 %.
    max_jerk_growth: float | None = 0.10
    thresholds: Thresholds = field(default_factory=Thresholds.refined)
    check: CheckConfig = field(default_factory=lambda: CheckConfig(with_mujoco=False))
    reach: ReachConfig | None = field(default_factory=ReachConfig)  # warm start; None: off
    repair: RepairConfig | None = None  # RepairConfig() to re-pose stuck runs
    dtype: torch.dtype = torch.float32
    device: str = "cpu"
    progress: bool = False  # a bar of rounds (elgar_phys.core.log: on a terminal only)
    on_round: Callable[[int, int], None] | None = None  # (steps done, step budget) per round


@dataclass
class RefineInfo:
    """How the solve went."""

    steps: int
    seconds: float
    passed: bool  # the thresholds held, and the jerk limit (RefineConfig.max_jerk_growth)
    report: CheckReport | None  # the last check of the solve
    terms: dict[str, float]  # final weighted terms
    history: list[dict[str, float]] = field(default_factory=list)  # per check: step, total, fails
    repaired_frames: int = 0  # frames re-posed by RepairConfig's blend


def motion_from_vector(x: torch.Tensor, template: Motion) -> Motion:
    """The template with its model joints and bow replaced by (T, 309) `x`; root, translation,
    jaw, eyes, body shape and the playing annotations stay the template's."""
    x = torch.as_tensor(x).detach().to("cpu", torch.float64)
    t = x.shape[0]
    rot = rot6d_to_matrix(x[:, :-3].reshape(t, NUM_MODEL_JOINTS, 6))
    aa = template.axis_angles()[:t].copy()
    aa[:, list(skeleton.MODEL_JOINTS)] = matrix_to_axis_angle(rot).numpy()
    bow = x[:, -3:].numpy()
    bow = bow / np.linalg.norm(bow, axis=-1, keepdims=True)
    return replace(template, poses=aa.reshape(t, -1), bow_dir=bow)


def joint_deviation_mm(a: Motion, b: Motion) -> dict[str, float]:
    """Mean distance (mm) between the FK joints of two motions of one body: away from the hands
    (body joints without the wrists), the hand joints, and the left fingertips."""
    from elgar_phys.motion.positions import motion_positions

    pa, fa = motion_positions(a)
    pb, fb = motion_positions(b)
    d = np.linalg.norm(fa.joints.numpy() - fb.joints.numpy(), axis=-1)
    hands = list(skeleton.LEFT_HAND_JOINTS + skeleton.RIGHT_HAND_JOINTS)
    return {"body_mm": float(d[:, list(BODY_JOINTS_AWAY_FROM_HANDS)].mean() * 1e3),
            "body_max_mm": float(d[:, list(BODY_JOINTS_AWAY_FROM_HANDS)].max() * 1e3),
            "hands_mm": float(d[:, hands].mean() * 1e3),
            "left_tips_mm": float(np.linalg.norm(pa.left_fingertips - pb.left_fingertips,
                                                 axis=-1).mean() * 1e3)}


def refine_motion(motion: Motion, targets: PlayingTargets | None = None,
                  config: RefineConfig | None = None,
                  contact_string: np.ndarray | None = None) -> tuple[Motion, RefineInfo]:
    """Refine every frame of `motion` in one batch; returns (refined motion, info).

    `targets` (the audio's f0 and contact candidates) default to those the motion carries; with
    none, only the physics terms act. `contact_string` (default: the motion's own) picks the
    string of each stopped note where it can play the pitch.
    """
    config = config or RefineConfig()
    if motion.bow_dir is None:
        raise MotionError("refinement needs the bow: the motion has no bow_dir")
    config = replace(config, check=replace(config.check, device=config.device))
    start = time.perf_counter()
    if targets is None:
        targets = _own_targets(motion)
    if contact_string is None:
        contact_string = motion.contact_string
    objective = PhysicsObjective.for_motion(motion, config=config.objective,
                                            dtype=config.dtype, device=config.device)
    x_in = to_model_vector(motion).to(config.device, config.dtype)
    tg = objective.frame_targets(targets, reference=x_in, contact_string=contact_string)
    x = x_in.clone().requires_grad_(True)
    info = RefineInfo(0, 0.0, False, None, {})
    jerk_limit = None
    if config.max_jerk_growth is not None:
        jerk_in = metrics.jerk(motion_positions(motion)[0].joints, motion.fps)
        jerk_limit = (1.0 + config.max_jerk_growth) * max(jerk_in, 1.0)
    terms: dict[str, torch.Tensor] = {}
    n_rounds = math.ceil(config.steps / config.check_every)
    rounds = range(n_rounds)
    if config.progress:
        from elgar_phys.core.log import bar

        rounds = bar(rounds, desc="refine", unit="round")
    opt = _optimizer(x, config)
    done = 0
    exact_from = n_rounds - config.exact_rounds
    repairs = config.repair.times if config.repair is not None else 0
    previous: CheckReport | None = None
    for r in rounds:
        checked = done >= config.min_steps
        if checked and _check(x, motion, targets, config, info, done, terms, jerk_limit):
            break
        if checked and done > 0 and repairs > 0:
            if previous is not None and _repair(objective, x, tg, motion, targets, config,
                                                info, previous):
                opt = _optimizer(x, config)  # the curvature history is of the old point
                repairs -= 1
            previous = info.report
        if done == 0 and config.reach is not None:  # a motion that passes is left as it is
            reached = reach_contacts(objective, x_in, tg, config.reach)
            if config.reach.lift:
                reached = lift_fingers(objective, reached, tg, config.reach)
            if config.reach.bow:
                reached = reach_bow(objective, reached, tg, config.reach)
            with torch.no_grad():
                x.copy_(reached)
        if r == exact_from and objective.sdf_mode == "linear":
            objective.set_sdf_mode("tape")
        n = min(config.check_every, config.steps - done)
        terms = _solve(objective, x, tg, opt, n, config)
        done += n
        if config.on_round is not None:
            config.on_round(done, config.steps)
    else:
        _check(x, motion, targets, config, info, done, terms, jerk_limit)
    info.steps = done
    info.seconds = time.perf_counter() - start
    info.terms = {k: float(v.detach()) for k, v in terms.items()}
    return motion_from_vector(x, motion), info


def refine_in_blocks(motion: Motion, targets: PlayingTargets | None = None,
                     config: RefineConfig | None = None, block_frames: int = 1800,
                     overlap_frames: int = 30) -> tuple[Motion, RefineInfo]:
    """`refine_motion` on blocks of `block_frames` that overlap by `overlap_frames`, blended
    linearly across each overlap (6D rotations and bow vector, re-orthonormalised on the way
    out): L-BFGS keeps a history of the whole solution, so one batch of a long recording would
    hold gigabytes. A motion of one block is refined whole. The info's report is the last
    block's; `passed` holds when every block passed."""
    config = config or RefineConfig()
    t = motion.num_frames
    if t <= block_frames:
        return refine_motion(motion, targets, config)
    if not 0 <= overlap_frames < block_frames // 2:
        raise ValueError("overlap_frames must be in [0, block_frames / 2)")

    start = time.perf_counter()
    if targets is None:
        targets = _own_targets(motion)
    weight = np.zeros(t)
    blended = np.zeros((t, MODEL_DIM))
    info = RefineInfo(0, 0.0, True, None, {})
    step = block_frames - overlap_frames
    for a in range(0, t - overlap_frames, step):
        b = min(a + block_frames, t)
        block, block_info = refine_motion(motion.slice(a, b), targets_window(targets, a, b - a),
                                          config)
        ramp = np.ones(b - a)
        if a > 0:
            ramp[:overlap_frames] = np.linspace(0.0, 1.0, overlap_frames + 2)[1:-1]
        if b < t:
            ramp[-overlap_frames:] = np.linspace(1.0, 0.0, overlap_frames + 2)[1:-1]
        blended[a:b] += ramp[:, None] * to_model_vector(block).numpy()
        weight[a:b] += ramp
        info.steps = max(info.steps, block_info.steps)
        info.passed &= block_info.passed
        info.report, info.terms = block_info.report, block_info.terms
        info.history += block_info.history
    info.seconds = time.perf_counter() - start
    return motion_from_vector(torch.as_tensor(blended / weight[:, None]), motion), info


def _repair(objective: PhysicsObjective, x: torch.Tensor, tg: FrameTargets, motion: Motion,
            targets: PlayingTargets, config: RefineConfig, info: RefineInfo,
            previous: CheckReport) -> bool:
    """Blend the runs stuck deep since the previous check (`RepairConfig`), keeping only those
    the blend leaves shallower: a straight blend between a thumb behind the neck and one
    beside it passes through the neck. True when any run was blended."""
    repair = config.repair
    runs = deep_runs(info.report, repair, previous)
    if not runs:
        return False
    blended = blend_runs(x, runs)
    after = deep_depth_mm(check_motion(motion_from_vector(blended, motion), targets,
                                       config=config.check), repair)
    before = deep_depth_mm(info.report, repair)
    kept = [(a, b) for a, b in runs if after[a:b].max() < before[a:b].max()]
    if not kept:
        return False
    with torch.no_grad():
        x.copy_(blended if kept == runs else blend_runs(x, kept))
        objective.attach_reference(tg, blend_runs(tg.reference, kept))
    info.repaired_frames += sum(b - a for a, b in kept)
    return True


def _own_targets(motion: Motion) -> PlayingTargets:
    """The targets a motion carries (its f0 or contacts), or none to play (physics only)."""
    return targets_for_motion(motion) or targets_from_f0(np.zeros(motion.num_frames))


def _optimizer(x: torch.Tensor, config: RefineConfig) -> torch.optim.Optimizer:
    if config.optimizer == "lbfgs":
        return torch.optim.LBFGS([x], lr=1.0, max_iter=config.check_every,
                                 history_size=20, line_search_fn="strong_wolfe",
                                 tolerance_grad=1e-9, tolerance_change=1e-12)
    if config.optimizer == "adam":
        return torch.optim.Adam([x], lr=config.lr)
    raise ValueError(f"optimizer must be 'lbfgs' or 'adam', not {config.optimizer!r}")


def _solve(objective: PhysicsObjective, x: torch.Tensor, tg: FrameTargets,
           opt: torch.optim.Optimizer, steps: int, config: RefineConfig
           ) -> dict[str, torch.Tensor]:
    """`steps` iterations on a fixed active set (refreshed first): L-BFGS needs one function."""
    last: dict[str, torch.Tensor] = {}
    first = True

    def closure() -> torch.Tensor:
        nonlocal first, last
        opt.zero_grad()
        last = objective(x, tg, refresh=first)
        first = False
        last["total"].backward()
        return last["total"]

    before = x.detach().clone()
    if isinstance(opt, torch.optim.LBFGS):
        opt.param_groups[0]["max_iter"] = steps
        opt.param_groups[0]["max_eval"] = int(steps * 1.25)
        opt.step(closure)
    else:
        for _ in range(steps):
            closure()
            opt.step()
    if not torch.isfinite(x).all():
        # The strong-Wolfe line search can interpolate a step of NaN from two trial points at
        # one place; the round is undone and the curvature history, which led there, dropped.
        with torch.no_grad():
            x.copy_(before)
        opt.state.clear()
        first = True
        closure()
    return last


def _check(x: torch.Tensor, motion: Motion, targets: PlayingTargets, config: RefineConfig,
           info: RefineInfo, step: int, terms: dict[str, torch.Tensor],
           jerk_limit: float | None) -> bool:
    """Check the current solution; True when the solve may stop."""
    report = check_motion(motion_from_vector(x, motion), targets, config=config.check,
                          thresholds=config.thresholds)
    jerk = report.summary.get("jerk_m_s3")
    smooth = jerk_limit is None or jerk is None or not np.isfinite(jerk) or jerk <= jerk_limit
    info.report, info.passed = report, report.passed and smooth
    total = float(terms["total"].detach()) if terms else float("nan")
    info.history.append({"step": step, "total": total, "failures": len(report.failures)})
    return info.passed and config.stop_when_passing



