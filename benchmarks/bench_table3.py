"""Reproduce the paper's Table 3 on this machine: inverse solve and forward check times, scaling, memory.

Paper (Intel Xeon E5-1650 0 @ 3.20 GHz, 10 ms simulated, 0.001 ms steps): Example 1 (positions only,
partially constrained) 6, 8, 10 s and Example 2 (positions and gradients, fully constrained) 8, 11,
14 s for 8, 10, 12 elements. Here: the same 10 ms at the same output resolution (10001 samples).
The partially constrained integration uses generalized-alpha steps of 2e-5 s (quintic Hermite to
the output samples); the forward check (msc.pipeline.integrate, compiled) takes the inverse's step, as
examples/paper/*.yaml do, so that its tracking error is the integrators' agreement, not a step mismatch.

Run: .venv/bin/python benchmarks/bench_table3.py [--quick]
"""

from __future__ import annotations

import argparse
import resource
import sys
import time

import numpy as np

from msc.pipeline.ancf import Material, Mesh, build_model
from msc.pipeline.dynamics import InverseOptions, forward_check, inverse_dynamics
from msc.pipeline.plan import parse_plan
from msc.pipeline.trajectory import build_constraints, support_dofs_of

PAPER = {(1, 8): 6.0, (1, 10): 8.0, (1, 12): 10.0, (2, 8): 8.0, (2, 10): 11.0, (2, 12): 14.0}
PLAN = """\
body: {{length_m: 0.5, height_m: 0.2, width_m: 0.015, elements: {n}, gravity: true}}
motion: {{duration_s: 0.01, quarter_circle: {{radius_m: 0.25, gradients: {g}}}, profile: paper_quadratic}}
constraints: {c}
"""


def setup(example: int, n_el: int):
    g, c = ("none", "all_positions") if example == 1 else ("follow", "positions_and_gradients")
    plan = parse_plan(PLAN.format(n=n_el, g=g, c=c))
    mesh = Mesh.straight(n_el, 0.5, 0.2, 0.015)
    model = build_model(mesh, Material())
    return model, build_constraints(plan, mesh), support_dofs_of(plan)


def best_of(fn, repeat):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer repeats, scaling only up to 128 elements")
    args = ap.parse_args()
    repeat = 1 if args.quick else 3
    times = np.linspace(0.0, 0.01, 10001)
    print("Table 3 on this machine (10 ms, 10001 output samples = 0.001 ms resolution)")
    print(f"{'example':<9}{'elements':>9}{'paper s':>9}{'inverse s':>11}{'speed-up':>10}{'forward s':>11}"
          f"{'inv+fwd s':>11}{'speed-up':>10}{'track err m':>13}")
    for example in (1, 2):  # warm-up: numba cache load and the allocator's first-touch page faults
        model, cons, sup = setup(example, 8)
        inverse_dynamics(model, cons, sup, times, InverseOptions(time_step_s=2e-5 if example == 1 else 1e-4))
    for example in (1, 2):
        for n_el in (8, 10, 12):
            model, cons, sup = setup(example, n_el)
            opts = InverseOptions(time_step_s=2e-5 if example == 1 else 1e-4)
            t_inv, act = best_of(lambda: inverse_dynamics(model, cons, sup, times, opts), repeat)
            fopts = opts  # the inverse's step (2e-5 s for Example 1, 1e-4 s for Example 2)
            t_fwd, rep = best_of(lambda: forward_check(model, act, sup, fopts), 1)
            paper = PAPER[example, n_el]
            print(f"{example:<9}{n_el:>9}{paper:>9.0f}{t_inv:>11.4f}{paper / t_inv:>9.0f}x{t_fwd:>11.3f}"
                  f"{t_inv + t_fwd:>11.3f}{paper / (t_inv + t_fwd):>9.1f}x{rep.max_tracking_error_m:>13.2e}")
            sys.stdout.flush()
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(f"peak resident memory after the paper-size rows (whole process, Python included): {peak_mb:.0f} MB")
    print()
    print("Fully constrained inverse (Example 2 law) vs elements, 10001 samples:")
    print(f"{'elements':>9}{'inverse s':>11}{'us/sample':>11}{'us/(sample*element)':>21}")
    for n_el in (8, 32, 128) if args.quick else (8, 32, 128, 512):
        model, cons, sup = setup(2, n_el)
        t_inv, _ = best_of(lambda: inverse_dynamics(model, cons, sup, times), 1)
        print(f"{n_el:>9}{t_inv:>11.3f}{1e6 * t_inv / len(times):>11.1f}{1e6 * t_inv / len(times) / n_el:>21.3f}")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
