"""Throughput of the batched distance kernels on whatever device Warp picks.

Usage: python benchmarks/bench_kernels.py [--repeats 5]
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import numpy as np
import trimesh
import warp as wp
from timing import add_repeats, best_of

from elgar_phys.scene.kernels import (
    MeshSDF,
    segment_distance_pairs_wp,
    segment_distance_wp,
)
from elgar_phys.scene.warp_runtime import default_device, init_warp


def _best_time(fn: Callable[[], object], device: wp.Device, repeats: int) -> float:
    """Best wall time of ``fn`` after one warm-up call (which also triggers compilation)."""
    return best_of(fn, repeats, warmup=1, sync=lambda: wp.synchronize_device(device)).wall


def _vec3(rng: np.random.Generator, n: int, scale: float, device: wp.Device, grad=False):
    pts = (rng.uniform(-1.0, 1.0, size=(n, 3)) * scale).astype(np.float32)
    return wp.array(pts, dtype=wp.vec3, device=device, requires_grad=grad)


def _report(label: str, count: int, seconds: float) -> None:
    print(f"  {label:<44s} {count:>10,d}  {seconds * 1e3:9.2f} ms  {count / seconds:14,.0f} /s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_repeats(parser, 5)
    args = parser.parse_args()

    init_warp()
    device = wp.get_device(default_device())
    print(f"device: {device} ({device.name})")

    # A torus is concave, so the winding-number sign does real work; 100 x 50 x 2 = 10k faces.
    torus = trimesh.creation.torus(0.3, 0.08, major_sections=100, minor_sections=50)
    sdf = MeshSDF.from_trimesh(torus, device=str(device))
    print(f"mesh: torus, {len(torus.faces)} triangles, watertight={torus.is_watertight}")
    rng = np.random.default_rng(0)

    print("mesh queries                                      queries       time          rate")
    for n in (1_000, 10_000, 100_000):
        pts = _vec3(rng, n, 0.45, device)
        _report(f"signed_distance_wp N={n}", n, _best_time(
            lambda p=pts: sdf.signed_distance_wp(p), device, args.repeats))
    for n in (1_000, 10_000, 100_000):
        host = (rng.uniform(-1, 1, size=(n, 3)) * 0.45).astype(np.float32)
        _report(f"signed_distance (numpy in/out) N={n}", n, _best_time(
            lambda p=host: sdf.signed_distance(p), device, args.repeats))

    n = 100_000
    pts = _vec3(rng, n, 0.45, device, grad=True)

    def forward_backward() -> None:
        tape = wp.Tape()
        with tape:
            out = sdf.signed_distance_wp(pts)
        tape.backward(grads={out.sdf: wp.ones(n, dtype=float, device=device)})
        tape.zero()

    _report(f"signed_distance_wp + Tape backward N={n}", n,
            _best_time(forward_backward, device, args.repeats))

    k = 8
    for n in (1_000, 10_000, 100_000):
        a, b = _vec3(rng, n, 0.45, device), _vec3(rng, n, 0.45, device)
        r = wp.full(n, 0.01, dtype=float, device=device)
        _report(f"capsule_signed_distance_wp N={n} K={k}", n * k, _best_time(
            lambda a=a, b=b, r=r: sdf.capsule_signed_distance_wp(a, b, r, k), device, args.repeats))

    print("segment queries                                     pairs       time          rate")
    for n in (1_000, 10_000, 100_000, 1_000_000):
        segs = [_vec3(rng, n, 0.5, device) for _ in range(4)]
        _report(f"segment_distance_wp N={n}", n, _best_time(
            lambda s=segs: segment_distance_wp(*s), device, args.repeats))
    strings = [_vec3(rng, 4, 0.5, device) for _ in range(2)]
    for frames in (1_000, 10_000, 100_000):
        fingers = [_vec3(rng, frames * 10, 0.5, device) for _ in range(2)]  # 10 finger bones
        _report(f"pairs: {frames} frames x 10 fingers x 4 strings", frames * 40, _best_time(
            lambda f=fingers: segment_distance_pairs_wp(*f, *strings), device, args.repeats))


if __name__ == "__main__":
    main()
