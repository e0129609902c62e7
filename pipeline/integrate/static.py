"""Static equilibrium of the beam (the quasi-static limit of the equations of motion) and its
sensitivities, on the compiled residual and tangent of steps.py.

Equilibrium: Q_k(q) + s (Q_g + Q_load + sum_ch p_ch K_ch q) = 0 on the free dofs, with the load factor
s stepped to 1 (a step that does not converge is halved, down to 1/1024 of the load). Newton with the
exact tangent K = K_k - s sum_ch p_ch K_ch (banded LU).

Sensitivities: at an equilibrium q(theta), d q_free/d theta = K^-1 dQ/d theta (implicit function
theorem on R(q, theta) = Q(q, theta) = 0 with -dR/dq = K). For a chamber pressure p_ch the right-hand
side is K_ch q; for a stiffness factor (Q_k linear in E) it is Q_k(q) / E.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from ..ancf.forces import BeamModel
from ..errors import ConvergenceError
from . import steps
from .forward import Loads, build_system, workspace
from .linalg import band_lu_solve
from .steps import factorize_newton_matrix, residual_into


@dataclass(frozen=True)
class StaticSolution:
    q: NDArray  # (n_dof,) equilibrium coordinates
    load_factors: NDArray  # (n_steps,) load factors reached, ending at 1
    iterations: int  # total Newton iterations


@njit(cache=True, fastmath={"contract"})
def _newton(system, w, x, load_scale, tol, residual_tol, max_iterations):
    """Newton on the free coordinates x at a fixed load factor; returns (iterations, converged)."""
    n = x.shape[0]
    for it in range(max_iterations):
        for j in range(n):
            w.q[0, system.free[j]] = x[j]
        residual_into(system, w, load_scale)
        if factorize_newton_matrix(system, w, 1.0, 0.0, 0.0, load_scale) != 0:
            return it + 1, False
        r_norm = 0.0
        for j in range(n):
            w.da[j] = -w.r[j]
            r_norm += w.r[j] * w.r[j]
        band_lu_solve(w.ab, system.kl, system.ku, w.piv, w.da)
        step, size = 0.0, 0.0
        for j in range(n):
            x[j] += w.da[j]
            step += w.da[j] * w.da[j]
            size += x[j] * x[j]
        if not np.isfinite(step):
            return it + 1, False
        if np.sqrt(step) <= tol * max(1.0, np.sqrt(size)) and np.sqrt(r_norm) <= residual_tol:
            return it + 1, True
    return max_iterations, False



def _pressure_loads(pressures_pa, chamber_blocks) -> Loads | None:
    if chamber_blocks is None:
        return None
    p = np.atleast_1d(np.asarray(pressures_pa, dtype=float)).reshape(1, -1)
    return Loads(pressure_times_s=np.zeros(1), pressures_pa=p, chamber_blocks=chamber_blocks)


def solve_static(
    model: BeamModel,
    fixed_dofs: NDArray,
    load: NDArray | None = None,
    gravity: bool = True,
    pressures_pa: NDArray | None = None,
    chamber_blocks: NDArray | None = None,
    load_steps: int = 10,
    q0: NDArray | None = None,
    tol: float = 1e-10,
    max_iterations: int = 25,
) -> StaticSolution:
    """Equilibrium Q_k(q) + s (Q_g + load + sum_ch p_ch K_ch q) = 0, with s stepped to 1.

    load: (n_dof,) constant generalized force (N, N m); pressures_pa (n_ch,) with chamber_blocks
    (n_ch, n_el, 12, 12): follower chamber loads; q0: the start (default the reference geometry).
    """
    n_dof = model.n_dof
    loads = _pressure_loads(pressures_pa, chamber_blocks)
    if load is not None:
        load = np.asarray(load, dtype=float).reshape(1, n_dof)
        loads = Loads(force_times_s=np.zeros(1), forces=load,
                      **({} if loads is None else dict(pressure_times_s=loads.pressure_times_s,
                                                       pressures_pa=loads.pressures_pa,
                                                       chamber_blocks=loads.chamber_blocks)))
    system = build_system(model, fixed_dofs, loads, None, damping=False, gravity=gravity, n_steps=0)
    w = workspace(system, n_dof)
    q = np.array(model.mesh.reference if q0 is None else q0, dtype=float)
    w.q[0] = q
    steps._loads_at(system, 0.0, w)
    constant = (model.gravity_force if gravity else 0.0) + (0.0 if load is None else load[0])
    residual_tol = 1e-6 * max(float(np.linalg.norm(constant)), 1.0)
    x = q[system.free].copy()
    factors, s, step, total = [], 0.0, 1.0 / load_steps, 0
    while s < 1.0 - 1e-14:
        target = min(1.0, s + step)
        if 1.0 - target < 1e-12:  # ten steps of 0.1 sum to 0.9999999999999999
            target = 1.0
        trial = x.copy()
        iterations, ok = _newton(system, w, trial, target, tol, residual_tol, max_iterations)
        total += iterations
        if not ok:
            step *= 0.5
            if step < 1.0 / (1024 * load_steps):
                raise ConvergenceError(
                    f"static Newton did not converge at load factor {target:.4g}; "
                    "increase load_steps or reduce the load"
                )
            continue
        x, s = trial, target
        factors.append(s)
    q[system.free] = x
    return StaticSolution(q=q, load_factors=np.array(factors), iterations=total)


def equilibrium_sensitivity(
    model: BeamModel,
    q: NDArray,
    fixed_dofs: NDArray,
    rhs: NDArray,
    gravity: bool = True,
    pressures_pa: NDArray | None = None,
    chamber_blocks: NDArray | None = None,
) -> NDArray:
    """X = K(q)^-1 rhs on the free dofs: rhs (n_dof, m) = dQ/d theta for m parameters; returns the
    sensitivities dq/d theta (n_dof, m), zero on the fixed dofs. K includes the follower pressures."""
    n_dof = model.n_dof
    system = build_system(model, fixed_dofs, _pressure_loads(pressures_pa, chamber_blocks), None,
                          damping=False, gravity=gravity, n_steps=0)
    w = workspace(system, n_dof)
    w.q[0] = np.asarray(q, dtype=float)
    steps._loads_at(system, 0.0, w)
    if factorize_newton_matrix(system, w, 1.0, 0.0, 0.0, 1.0) != 0:
        raise ConvergenceError("the tangent stiffness is singular at this equilibrium; check the supports")
    rhs = np.asarray(rhs, dtype=float).reshape(n_dof, -1)
    out = np.zeros_like(rhs)
    for j in range(rhs.shape[1]):
        col = np.ascontiguousarray(rhs[system.free, j])
        band_lu_solve(w.ab, system.kl, system.ku, w.piv, col)
        out[system.free, j] = col
    return out
