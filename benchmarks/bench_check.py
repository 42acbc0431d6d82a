"""Speed of a full `check` (replay + kernels + metrics), and of the warp kernels against the
same distance queries done frame by frame with trimesh, measured side by side in one run.

    python benchmarks/bench_check.py [--motion M.npz --bow B.npz] [--frames 5400] [--repeat 3]
                                  [--threads N] [--device cpu|cuda] [--trimesh-frames 0]

Without --motion it uses the shared real sample when present, else the built-in demo motion;
it is tiled (back and forth) to each requested length. 5400 frames = 3 minutes at 30 fps.
The full check is timed with one thread and with N (default: one per core) side by side; the
CPU seconds the process used are printed beside the wall time, as they hardly depend on what
else the machine runs. `--device` is the check's warp device (CheckConfig.device: the MuJoCo
replay, FK and metrics stay on the CPU); `--trimesh-frames 0` skips the trimesh loop (it needs
rtree, which a bare GPU machine lacks).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from timing import add_repeats, best_of

from elgar_phys.audio.targets import targets_from_f0
from elgar_phys.check.measure import CheckConfig, check_motion
from elgar_phys.geometry.cello import default_cello
from elgar_phys.geometry.cello_mesh import cello_meshes
from elgar_phys.geometry.kinematics import BodyModel
from elgar_phys.motion.file import Motion, load_motion
from elgar_phys.motion.positions import motion_positions
from elgar_phys.scene.primitives import pose_primitives, primitive_layout
from elgar_phys.scene.queries import (
    BODY_PARTS,
    CAPSULE_SAMPLES,
    NECK_PARTS,
    penetration_by_class,
)
from elgar_phys.scene.warp_runtime import warp_device

ROOT = Path(__file__).resolve().parents[1]
SPD = ROOT.parent / "shared" / "reference" / "spd_cello01"


def default_motion() -> Motion:
    if (SPD / "cello01_smplx.npz").exists():
        return load_motion(SPD / "cello01_smplx.npz",
                           bow=SPD / "cello01_bow_contact_instrument_frame.npz")
    from elgar_phys.synth.performer import demo_motion

    return demo_motion()


def tile(m: Motion, n: int) -> Motion:
    reps = int(np.ceil(n / m.num_frames))
    idx = np.concatenate([np.arange(m.num_frames)[:: (1 if k % 2 == 0 else -1)]
                          for k in range(reps)])[:n]
    f0 = np.where(np.arange(n) % 60 < 45, 220.0, 0.0)
    return Motion(poses=m.poses[idx], trans=m.trans[idx], betas=m.betas, fps=m.fps,
                  bow_dir=m.bow_dir[idx], f0=f0)


def compile_seconds(device: str = "cpu") -> float:
    """First query in a fresh process with an empty kernel cache, minus the same with a warm one."""
    code = ("import time; t=time.perf_counter(); import numpy as np; "
            f"from elgar_phys.scene.queries import cello_sdfs; s=cello_sdfs(None, {device!r}); "
            "s['all'].capsule_clearance(np.zeros((1,3)), np.ones((1,3)), 0.01); "
            "from elgar_phys.scene.kernels import segment_distance; "
            "segment_distance(np.zeros((1,3)),np.ones((1,3)),np.zeros((1,3)),np.ones((1,3)), "
            f"device={device!r}); print(time.perf_counter()-t)")

    def run(cache: str) -> float:
        env = dict(os.environ, WARP_CACHE_PATH=cache)
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                             text=True, check=True)
        return float(out.stdout.strip().splitlines()[-1])

    with tempfile.TemporaryDirectory() as tmp:
        cold = run(tmp)
        warm = run(tmp)
    return cold - warm


def trimesh_per_frame(posed, layout, frames: np.ndarray) -> float:
    """Seconds per frame for the check's mesh queries done with trimesh, one frame at a time."""
    import trimesh

    meshes = cello_meshes(default_cello())
    groups = {"body": trimesh.util.concatenate([meshes[k] for k in BODY_PARTS]),
              "neck": trimesh.util.concatenate([meshes[k] for k in NECK_PARTS]),
              "all": trimesh.util.concatenate(list(meshes.values()))}
    hand = layout.capsules(groups=("hand",))
    rest = layout.capsules(groups=("torso", "arm", "leg", "foot", "head"))
    s = np.linspace(0.0, 1.0, CAPSULE_SAMPLES)[:, None]
    a = posed.capsule_a.numpy()
    b = posed.capsule_b.numpy()
    palms = posed.palm_points.numpy()
    ba, bb = posed.bow_a.numpy(), posed.bow_b.numpy()
    t0 = time.perf_counter()
    for f in frames:
        def samples(idx, a=a[f], b=b[f]):
            return (a[idx][:, None] + s[None] * (b[idx] - a[idx])[:, None]).reshape(-1, 3)

        for key in ("body", "neck"):
            trimesh.proximity.signed_distance(groups[key], samples(hand))
            trimesh.proximity.signed_distance(groups[key], palms[f].reshape(-1, 3))
        trimesh.proximity.signed_distance(groups["all"], samples(rest))
        bow = (ba[f][:, None] + s[None] * (bb[f] - ba[f])[:, None]).reshape(-1, 3)
        trimesh.proximity.signed_distance(groups["all"], bow)
    return (time.perf_counter() - t0) / len(frames)


def bench_length(m: Motion, threads: int, repeat: int, trimesh_frames: int,
                 device: str = "cpu") -> None:
    """Time one motion: full check with `threads` and with one, its parts, and trimesh."""
    n = m.num_frames
    geom = default_cello()
    targets = targets_from_f0(m.f0)

    def timed(**cfg):
        return best_of(lambda: check_motion(m, targets, config=CheckConfig(**cfg, device=device)),
                       repeat)

    full = timed(threads=threads)
    serial = timed(threads=1)
    no_mj = timed(threads=1, with_mujoco=False)
    torch.set_num_threads(1)
    _, fk = motion_positions(m)
    layout = primitive_layout(BodyModel.from_betas(m.betas, dtype=torch.float64))
    posed = pose_primitives(fk, layout, torch.as_tensor(m.bow_dir), geom.bow_stick_side)
    played = np.full(n, 3)
    kernels = best_of(lambda: penetration_by_class(posed, layout, played, geom, device=device),
                      repeat)
    print(f"{n} frames ({n / m.fps:.0f} s of motion), warp on {device}, wall s / process CPU s:")
    print(f"  full check, {threads} threads {full[0]:6.2f} / {full[1]:5.2f}   "
          f"{n / full[0]:7.0f} frames/s")
    print(f"  full check, 1 thread    {serial[0]:6.2f} / {serial[1]:5.2f}   "
          f"{n / serial[0]:7.0f} frames/s")
    print(f"    of which MuJoCo       {serial[0] - no_mj[0]:6.2f} / "
          f"{serial[1] - no_mj[1]:5.2f}   (replay, contacts, chair distance)")
    print(f"    warp queries          {kernels[0]:6.2f} / {kernels[1]:5.2f}   "
          f"{n / kernels[0]:7.0f} frames/s")
    if trimesh_frames < 1:
        return
    frames = np.linspace(0, n - 1, trimesh_frames).astype(int)
    per_frame = trimesh_per_frame(posed, layout, frames)
    print(f"  trimesh per frame       {per_frame * n:6.0f}          (mesh queries only, "
          f"{per_frame * 1e3:.0f} ms/frame over {len(frames)} frames)")
    print(f"  speed-up of the warp kernels over the trimesh loop: "
          f"{per_frame * n / kernels[0]:.0f}x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--motion", type=Path)
    parser.add_argument("--bow", type=Path)
    parser.add_argument("--frames", type=int, nargs="+", default=[5400])
    add_repeats(parser, 3)
    parser.add_argument("--trimesh-frames", type=int, default=5,
                        help="frames timed for the trimesh loop (it is slow; 0: skip it)")
    parser.add_argument("--device", default="cpu",
                        help="the check's warp device: cpu | cuda | cuda:N (default cpu)")
    parser.add_argument("--threads", type=int, default=None,
                        help="threads of the parallel check (default: one per core)")
    args = parser.parse_args()
    threads = CheckConfig(threads=args.threads).resolved_threads()
    base = load_motion(args.motion, bow=args.bow) if args.motion else default_motion()
    device = warp_device(args.device)
    print(f"warp device: {device}; cpu cores: {os.cpu_count()}; "
          f"load average before: {os.getloadavg()[0]:.1f}")
    print(f"kernel compile (empty cache, excluded below): {compile_seconds(device):.1f} s")
    warm = tile(base, 64)
    # Build the scene and SDFs, load the kernels.
    check_motion(warm, targets_from_f0(warm.f0), config=CheckConfig(device=device))
    for n in args.frames:
        bench_length(tile(base, n), threads, args.repeats, args.trimesh_frames, device)
    print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
