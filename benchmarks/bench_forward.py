"""Forward simulation speed: msc's compiled generalized-alpha against Exudyn's, per step per DOF.

The same beam and the same steps for both: the demo's PneuNet-sized actuator (L = 0.112 m, H = 0.015 m,
w = 0.015 m, silicone E = 1.2 MPa, rho = 1130 kg/m^3), clamped at x = 0 and released from straight
under gravity, 500 steps of 0.1 ms (50 ms), generalized-alpha with rho_inf = 0.5, at 8, 64 and 256
elements, with damping on (msc: Navier-Stokes mu = 1000 Pa s; Exudyn: its cable's axial and bending
damping mu A and mu I, the Kelvin-Voigt analogue) and off. Each figure is the wall time of the whole
solve call (set-up included) divided by steps and DOFs, the best of the repeats, msc and Exudyn
alternating (paired) so that both see the same machine load.

The elements differ: msc's is the planar fully parameterized ANCF beam of the paper (6 coordinates
per node, continuum stresses at 15 points per element, Poisson split), Exudyn's is its planar ANCF
cable (ObjectANCFCable2D, 4 coordinates per node, Euler-Bernoulli), which has no planar fully
parameterized element. The tip sag printed beside the times says they solve the same problem (the
static Euler-Bernoulli sag under self-weight is 9.7 mm; the dynamic tip overshoots it).

Exudyn is not a dependency of msc: `.venv/bin/pip install exudyn` (or `pip install -e '.[bench]'`).
Run: .venv/bin/python benchmarks/bench_forward.py [--repeats 5] [--elements 8 64 256]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings

import numpy as np

from msc.pipeline.ancf import Material, Mesh, build_model, clamped_dofs
from msc.pipeline.integrate import GeneralizedAlpha, integrate

L, H, W, E, RHO, MU = 0.112, 0.015, 0.015, 1.2e6, 1130.0, 1000.0
STEPS, DT, RHO_INF = 500, 1e-4, 0.5


def msc_run(n_el: int, damping: bool) -> tuple[float, int, float]:
    mesh = Mesh.straight(n_el, L, H, W)
    model = build_model(mesh, Material(youngs_modulus_pa=E, density_kg_m3=RHO, viscosity_pa_s=MU if damping else 0.0))
    t0 = time.perf_counter()
    sol = integrate(model, mesh.reference, np.zeros(mesh.n_dof), STEPS * DT, DT, clamped_dofs(0), damping=damping,
                    scheme=GeneralizedAlpha(RHO_INF), output_times=np.array([0.0, STEPS * DT]))
    seconds = time.perf_counter() - t0
    return seconds, mesh.n_dof, float(sol.q[-1, 6 * n_el + 1])


def exudyn_run(n_el: int, damping: bool) -> tuple[float, int, float]:
    import exudyn as exu
    from exudyn.beams import GenerateStraightLineANCFCable2D
    from exudyn.utilities import ObjectANCFCable2D

    area, inertia = W * H, W * H**3 / 12.0
    system = exu.SystemContainer()
    mbs = system.AddSystem()
    cable = ObjectANCFCable2D(
        physicsMassPerLength=RHO * area, physicsBendingStiffness=E * inertia, physicsAxialStiffness=E * area,
        physicsBendingDamping=MU * inertia if damping else 0.0, physicsAxialDamping=MU * area if damping else 0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a deprecation notice of the helper
        nodes = GenerateStraightLineANCFCable2D(mbs, [0, 0, 0], [L, 0, 0], n_el, cable, massProportionalLoad=[0, -9.81, 0],
                                                fixedConstraintsNode0=[1, 1, 1, 1])[0]
    mbs.Assemble()
    settings = exu.SimulationSettings()
    settings.timeIntegration.numberOfSteps = STEPS
    settings.timeIntegration.endTime = STEPS * DT
    settings.timeIntegration.generalizedAlpha.spectralRadius = RHO_INF
    settings.timeIntegration.verboseMode = 0
    settings.solution.file.write = False
    settings.show.computationTime = False
    if n_el >= 64:  # Exudyn's sparse solver is its faster choice there (dense: 1.9 us/step/DOF at 64)
        settings.linearSolver.solverType = exu.LinearSolverType.EigenSparse
    t0 = time.perf_counter()
    mbs.SolveDynamic(settings)
    seconds = time.perf_counter() - t0
    tip = mbs.GetNodeOutput(nodes[-1], exu.OutputVariableType.Position)
    return seconds, mbs.systemData.ODE2Size(), float(tip[1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--elements", type=int, nargs="+", default=[8, 64, 256])
    args = ap.parse_args()
    try:
        import exudyn
    except ImportError:
        print("bench_forward.py needs Exudyn beside msc: .venv/bin/pip install exudyn", file=sys.stderr)
        raise SystemExit(2)
    print(f"forward simulation, {STEPS} steps of {DT * 1e3:g} ms, rho_inf {RHO_INF}; Exudyn {exudyn.__version__}")
    print(f"{'elements':>8} {'damping':>8} | {'msc DOF':>7} {'msc s':>8} {'ns/step/DOF':>11} {'tip mm':>7} | "
          f"{'Exudyn DOF':>10} {'Exudyn s':>9} {'ns/step/DOF':>11} {'tip mm':>7} | {'Exudyn/msc':>10}")
    for n_el in args.elements:
        for damping in (True, False):
            msc_run(n_el, damping)  # warm-up: numba's cache and first-touch pages
            best = {"msc": np.inf, "exudyn": np.inf}
            out = {}
            for _ in range(args.repeats):  # paired: alternate the two in every repeat
                for name, fn in (("msc", msc_run), ("exudyn", exudyn_run)):
                    seconds, n_dof, tip = fn(n_el, damping)
                    best[name] = min(best[name], seconds)
                    out[name] = (n_dof, tip)
                if max(best.values()) > 10.0:  # one slow solve is figure enough (Exudyn at 256 elements)
                    break
            per = {k: 1e9 * best[k] / STEPS / out[k][0] for k in best}
            print(f"{n_el:>8} {'on' if damping else 'off':>8} | {out['msc'][0]:>7} {best['msc']:>8.4f} {per['msc']:>11.0f} "
                  f"{1e3 * out['msc'][1]:>7.2f} | {out['exudyn'][0]:>10} {best['exudyn']:>9.4f} {per['exudyn']:>11.0f} "
                  f"{1e3 * out['exudyn'][1]:>7.2f} | {per['exudyn'] / per['msc']:>9.1f}x", flush=True)


if __name__ == "__main__":
    main()
