"""Reconstruction speed and memory: 100 frames x 20,000 points, 8 and 64 elements, both methods.

Run: .venv/bin/python benchmarks/bench_reconstruct.py
Two cases per mesh: the same material points in every frame (one factorization, the imaging/marker
case) and different points per frame (one banded solve per frame). Peak memory is the tracemalloc
peak of the reconstruction call (numpy allocations), input arrays excluded.
"""

import time
import tracemalloc

import numpy as np

from msc.pipeline.artifacts import PointCloud
from msc.pipeline.reconstruct import reconstruct

L, H, F, N = 0.5, 0.2, 100, 20_000


def make_cloud(shared: bool, rng) -> PointCloud:
    if shared:
        m = np.column_stack([rng.uniform(0, L, N), rng.uniform(-H / 2, H / 2, N)])
        material = np.tile(m, (F, 1))
    else:
        material = np.column_stack([rng.uniform(0, L, F * N), rng.uniform(-H / 2, H / 2, F * N)])
    th = np.pi / 2 * material[:, 0] / L
    spatial = np.column_stack([0.25 * np.sin(th), 0.25 * (np.cos(th) - 1)]) + material[:, 1:2] * np.column_stack(
        [np.sin(th), np.cos(th)])
    spatial += 1e-4 * rng.normal(size=spatial.shape)
    return PointCloud(np.arange(F) * 0.01, np.repeat(np.arange(F), N), material, spatial)


def main() -> None:
    rng = np.random.default_rng(0)
    print(f"{F} frames x {N} points ({F * N / 1e6:.1f} M points)")
    print(f"{'points':>9} {'elements':>8} {'method':>14} {'time (s)':>9} {'peak (MB)':>10} {'RMS (mm)':>9}")
    for shared in (True, False):
        cloud = make_cloud(shared, rng)
        for n_el in (8, 64):
            for method in ("least_squares", "mass_matrix"):
                tracemalloc.start()
                t0 = time.perf_counter()
                frames = reconstruct(cloud, (n_el, L, H), method)
                seconds = time.perf_counter() - t0
                peak = tracemalloc.get_traced_memory()[1] / 1e6
                tracemalloc.stop()
                label = "shared" if shared else "per-frame"
                print(f"{label:>9} {n_el:>8} {method:>14} {seconds:>9.2f} {peak:>10.0f} "
                      f"{1e3 * frames.rms_residual_m.mean():>9.4f}")


if __name__ == "__main__":
    main()
