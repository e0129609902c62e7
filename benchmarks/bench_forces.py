"""Cost of the ANCF force kernels and their Jacobians versus mesh size, and of batched forces.

Run:  .venv/bin/python benchmarks/bench_forces.py [--repeats N]

Times (median of repeats, wall clock) one evaluation of elastic + damping forces with the three
Jacobians (elastic_tangent, damping_matrix, damping_stiffness) at a generic deformed configuration
with a nonzero velocity, for 8, 64 and 512 elements of the paper's beam (Poisson split, plane
stress, mu = 3e4 Pa s). Then the batched Q_k + Q_v for 10001 configurations of an 8-element mesh
(one inverse-dynamics trajectory sampled at 10 kHz for 1 s): as elastic_forces + damping_forces
(two compiled passes) and as internal_forces (one fused pass: F once per point, the Poisson part at
the middle points of the 5 x 3 rule), and the fused pass per sample and element for larger meshes.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from msc.pipeline.ancf import (
    Material,
    Mesh,
    build_model,
    damping_forces,
    damping_matrix,
    damping_stiffness,
    elastic_forces,
    elastic_tangent,
)
from msc.pipeline.ancf.forces import internal_forces


def median_time(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def state(mesh: Mesh, n_samples: int | None = None, seed: int = 0):
    rng = np.random.default_rng(seed)
    shape = (mesh.n_dof,) if n_samples is None else (n_samples, mesh.n_dof)
    q = mesh.reference + 1e-3 * rng.standard_normal(shape)
    return q, rng.standard_normal(shape)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    material = Material()

    print("one evaluation at one configuration (median of %d), paper beam, split plane stress" % args.repeats)
    header = (f"{'n_el':>5} {'n_dof':>6} {'Q_k+Q_v':>10} {'K_el':>10} {'C_d':>10} {'K_v':>10} "
              f"{'total':>10} {'per el':>10} {'matrix':>7}")
    print(header)
    print(f"{'':>5} {'':>6} {'ms':>10} {'ms':>10} {'ms':>10} {'ms':>10} {'ms':>10} {'us':>10}")
    for n in (8, 64, 512):
        mesh = Mesh.straight(n, 0.5, 0.2, 0.015)
        model = build_model(mesh, material)
        q, v = state(mesh)
        t_f = median_time(lambda: (elastic_forces(model, q), damping_forces(model, q, v)), args.repeats)
        t_k = median_time(lambda: elastic_tangent(model, q), args.repeats)
        t_c = median_time(lambda: damping_matrix(model, q), args.repeats)
        t_v = median_time(lambda: damping_stiffness(model, q, v), args.repeats)
        total = t_f + t_k + t_c + t_v
        kind = "sparse" if n > 48 else "dense"
        print(f"{n:5d} {mesh.n_dof:6d} {1e3 * t_f:10.3f} {1e3 * t_k:10.3f} {1e3 * t_c:10.3f} {1e3 * t_v:10.3f} "
              f"{1e3 * total:10.3f} {1e6 * total / n:10.1f} {kind:>7}")

    n_samples = 10001
    mesh = Mesh.straight(8, 0.5, 0.2, 0.015)
    model = build_model(mesh, material)
    q, v = state(mesh, n_samples)
    repeats = max(1, args.repeats // 2)
    t_b = median_time(lambda: elastic_forces(model, q) + damping_forces(model, q, v), repeats)
    one = median_time(lambda: elastic_forces(model, q[0]) + damping_forces(model, q[0], v[0]), args.repeats)
    t_fused = median_time(lambda: internal_forces(model, q, v), repeats)
    one_fused = median_time(lambda: internal_forces(model, q[0], v[0]), args.repeats)
    print()
    print(f"batched Q_k + Q_v, {n_samples} configurations x 8 elements: {1e3 * t_b:.1f} ms "
          f"({1e6 * t_b / n_samples:.2f} us per configuration; one unbatched call: {1e6 * one:.1f} us)")
    print(f"fused internal_forces, same batch: {1e3 * t_fused:.1f} ms ({1e6 * t_fused / n_samples:.2f} us per "
          f"configuration, {t_b / t_fused:.2f}x; one unbatched call: {1e6 * one_fused:.1f} us)")
    print("fused internal_forces per sample and element (15 points, threads over samples):")
    for n, n_t in ((32, 2001), (128, 1001), (512, 251)):
        mesh = Mesh.straight(n, 0.5, 0.2, 0.015)
        model = build_model(mesh, material)
        q, v = state(mesh, n_t)
        t = median_time(lambda: internal_forces(model, q, v), repeats)
        print(f"  {n:4d} elements x {n_t:5d} samples: {1e9 * t / (n * n_t):7.1f} ns")


if __name__ == "__main__":
    main()
