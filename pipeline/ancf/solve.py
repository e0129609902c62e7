"""Static (Newton with load steps) and implicit dynamic (generalized-alpha) solvers for the beam.

Equations of motion (paper Sect. 5.2): M q'' = Q_k(q) + Q_v(q, q') + Q_g + Q_ext(t, q, q').
Supports are coordinate constraints q_f = q_f(0): the fixed dofs are removed from the unknowns.

The damped spectrum of the paper's beam reaches about -1.2e6 1/s (ancf-reference.md section 3),
so explicit schemes would need dt < 1.6e-6 s. The generalized-alpha method of Chung & Hulbert
(1993), in the form of Arnold & Bruls (2007), is second order, unconditionally stable, and its
spectral radius at infinity ``rho_inf`` sets how strongly the stiff, non-physical modes are damped
(1: none, trapezoidal rule, energy-conserving for linear systems; 0: annihilated in one step).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from .forces import (
    BeamModel,
    _vectors,
    damping_forces,
    element_damping_matrix,
    element_damping_stiffness,
    element_elastic_tangent,
    elastic_forces,
    elastic_tangent,
    strain_energy,
)
from .mesh import SPARSE_THRESHOLD, assemble_matrix

#: force_fn(t, q, qdot) -> (Q (n_dof,), dQ/dq (n_dof, n_dof) or None). Applied forces besides gravity.
ForceFunction = Callable[[float, NDArray, NDArray], tuple[NDArray, NDArray | None]]


class ConvergenceError(RuntimeError):
    """Newton did not converge; the message says where and what to try."""


def free_dofs(n_dof: int, *fixed: NDArray) -> NDArray:
    """Sorted indices of the coordinates in none of the given index sets (supports, constraints)."""
    mask = np.ones(n_dof, dtype=bool)
    for taken in fixed:
        mask[np.asarray(taken, dtype=int)] = False
    return np.flatnonzero(mask)


def _dense(A) -> NDArray:
    return A.toarray() if sp.issparse(A) else np.asarray(A)


def _solve(A, b: NDArray) -> NDArray:
    if sp.issparse(A):
        return spla.spsolve(A.tocsc(), b)
    return sla.solve(A, b, assume_a="gen", check_finite=False)


def _restrict(A, free: NDArray):
    if sp.issparse(A):
        return A.tocsr()[free][:, free]
    return A[np.ix_(free, free)]


# --- statics ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StaticSolution:
    q: NDArray  # (n_dof,) equilibrium coordinates
    load_factors: NDArray  # (n_steps,) load factors reached, ending at 1
    iterations: int  # total Newton iterations


def solve_static(
    model: BeamModel,
    fixed_dofs: NDArray,
    load: NDArray | None = None,
    follower: ForceFunction | None = None,
    gravity: bool = True,
    load_steps: int = 10,
    q0: NDArray | None = None,
    tol: float = 1e-10,
    max_iterations: int = 25,
) -> StaticSolution:
    """Equilibrium Q_k(q) + s (Q_g + load + follower(q)) = 0, with s stepped to 1 (load steps).

    A step that does not converge is halved (down to 1/1024 of the load) before giving up.
    """
    q = np.array(model.mesh.reference if q0 is None else q0, dtype=float)
    free = free_dofs(model.n_dof, fixed_dofs)
    constant = np.zeros(model.n_dof) if load is None else np.asarray(load, float)
    if gravity:
        constant = constant + model.gravity_force
    zero_v = np.zeros(model.n_dof)
    scale = max(np.linalg.norm(constant), 1.0)

    def residual_and_jacobian(q: NDArray, s: float):
        R = elastic_forces(model, q) + s * constant
        K = _dense(elastic_tangent(model, q))
        if follower is not None:
            Qf, dQf = follower(0.0, q, zero_v)
            R = R + s * Qf
            if dQf is not None:
                K = K - s * _dense(dQf)
        return R[free], K[np.ix_(free, free)]

    factors, s, step, total = [], 0.0, 1.0 / load_steps, 0
    while s < 1.0 - 1e-14:
        target = min(1.0, s + step)
        trial = q.copy()
        for it in range(max_iterations):
            R, K = residual_and_jacobian(trial, target)
            total += 1
            dq = np.linalg.solve(K, R)
            trial[free] += dq
            if np.linalg.norm(dq) <= tol * max(1.0, np.linalg.norm(trial)) and np.linalg.norm(R) <= 1e-6 * scale:
                break
        else:
            step *= 0.5
            if step < 1.0 / (1024 * load_steps):
                raise ConvergenceError(
                    f"static Newton did not converge at load factor {target:.4g}; "
                    "increase load_steps or reduce the load"
                )
            continue
        q, s = trial, target
        factors.append(s)
    return StaticSolution(q=q, load_factors=np.array(factors), iterations=total)


# --- dynamics -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class DynamicSolution:
    t: NDArray  # (n_out,) s
    q: NDArray  # (n_out, n_dof)
    qdot: NDArray  # (n_out, n_dof)
    qddot: NDArray  # (n_out, n_dof)
    newton_iterations: int


@dataclass(frozen=True)
class GeneralizedAlpha:
    """Chung-Hulbert parameters from the spectral radius at infinity rho_inf in [0, 1]."""

    rho_inf: float = 0.5

    @property
    def alpha_m(self) -> float:
        return (2.0 * self.rho_inf - 1.0) / (self.rho_inf + 1.0)

    @property
    def alpha_f(self) -> float:
        return self.rho_inf / (self.rho_inf + 1.0)

    @property
    def gamma(self) -> float:
        return 0.5 + self.alpha_f - self.alpha_m

    @property
    def beta(self) -> float:
        return 0.25 * (self.gamma + 0.5) ** 2

    def newton_factors(self, dt: float) -> tuple[float, float]:
        """(dq/dq'', dq'/dq'') of one step: the weights of K_t and C_t in the Newton matrix."""
        scale = (1.0 - self.alpha_f) / (1.0 - self.alpha_m)
        return dt * dt * self.beta * scale, dt * self.gamma * scale

    def step(self, q, v, a, acc, acc_new, dt: float):
        """(q, q', a) at the new time from the old state and the new acceleration q'' = acc_new.

        a is the acceleration-like variable: (1 - alpha_m) a_new + alpha_m a = (1 - alpha_f) acc_new + alpha_f acc.
        """
        am, af = self.alpha_m, self.alpha_f
        a_new = ((1.0 - af) * acc_new + af * acc - am * a) / (1.0 - am)
        q_new = q + dt * v + dt * dt * ((0.5 - self.beta) * a + self.beta * a_new)
        v_new = v + dt * ((1.0 - self.gamma) * a + self.gamma * a_new)
        return q_new, v_new, a_new


def applied_forces(
    model: BeamModel, t: float, q: NDArray, v: NDArray, force_fn: ForceFunction | None, damping: bool, gravity: bool
) -> NDArray:
    """Q(t, q, q') = Q_k + Q_v + Q_g + Q_ext: the right-hand side of M q'' = Q."""
    Q = elastic_forces(model, q)
    if damping:
        Q = Q + damping_forces(model, q, v)
    if gravity:
        Q = Q + model.gravity_force
    if force_fn is not None:
        Q = Q + force_fn(t, q, v)[0]
    return Q


def integrate(
    model: BeamModel,
    q0: NDArray,
    v0: NDArray,
    t_end: float,
    dt: float,
    fixed_dofs: NDArray,
    force_fn: ForceFunction | None = None,
    damping: bool = True,
    gravity: bool = True,
    scheme: GeneralizedAlpha = GeneralizedAlpha(),
    output_times: NDArray | None = None,
    tol: float = 1e-10,
    max_iterations: int = 20,
    progress: Callable[[float], None] | None = None,
) -> DynamicSolution:
    """Integrate M q'' = Q from (q0, v0) at t = 0 to t_end with steps dt (generalized-alpha, Newton).

    The fixed dofs keep their initial values. Results are stored at ``output_times`` (default:
    every step); they must lie on the step grid. The Newton matrix is M + beta' K_t + gamma' C_t
    with K_t = -dQ/dq (elastic, viscous and applied) and C_t = -dQ/dq'.
    """
    n_steps = int(round(t_end / dt))
    if n_steps < 1 or abs(n_steps * dt - t_end) > 1e-9 * max(t_end, 1.0):
        raise ValueError(f"t_end = {t_end} s must be a positive multiple of dt = {dt} s")
    free = free_dofs(model.n_dof, fixed_dofs)
    M = model.mass_matrix
    sparse = model.mesh.n_elements > SPARSE_THRESHOLD
    M_newton = sp.csr_array(M) if sparse else M
    dq_da, dv_da = scheme.newton_factors(dt)

    grid = np.arange(n_steps + 1) * dt
    if output_times is None:
        out_index = np.arange(n_steps + 1)
    else:
        out_index = np.rint(np.asarray(output_times) / dt).astype(int)
        if (
            np.any(np.abs(out_index * dt - output_times) > 1e-9 * max(t_end, 1.0))
            or out_index.max() > n_steps
            or out_index.min() < 0  # a negative index would silently store the last step
        ):
            raise ValueError("output_times must lie on the integration step grid")
    store = np.zeros(n_steps + 1, dtype=bool)
    store[out_index] = True

    q, v = np.array(q0, float), np.array(v0, float)
    v[np.setdiff1d(np.arange(model.n_dof), free)] = 0.0
    acc = np.zeros(model.n_dof)
    acc[free] = _solve(_restrict(M_newton, free), applied_forces(model, 0.0, q, v, force_fn, damping, gravity)[free])
    a = acc.copy()  # the generalized-alpha acceleration-like variable
    rows_q, rows_v, rows_a, rows_t = [], [], [], []

    def keep(k: int) -> None:
        if store[k]:
            rows_t.append(grid[k]), rows_q.append(q.copy()), rows_v.append(v.copy()), rows_a.append(acc.copy())

    keep(0)
    iterations = 0
    for k in range(1, n_steps + 1):
        t = grid[k]
        acc_new = acc.copy()
        for it in range(max_iterations):
            q_new, v_new, _ = scheme.step(q, v, a, acc, acc_new, dt)
            Q = elastic_forces(model, q_new) + (model.gravity_force if gravity else 0.0)
            if damping:
                Q = Q + damping_forces(model, q_new, v_new)
            dQ_ext = None
            if force_fn is not None:
                Q_ext, dQ_ext = force_fn(t, q_new, v_new)
                Q = Q + Q_ext
            r = (M_newton @ acc_new - Q)[free]
            A = _newton_matrix(model, q_new, v_new, dq_da, dv_da, damping, sparse) + M_newton
            if dQ_ext is not None:
                A = A - dq_da * (sp.csr_array(dQ_ext) if sparse else _dense(dQ_ext))
            A = _restrict(A, free)
            da = -_solve(A, r)
            acc_new[free] += da
            iterations += 1
            if np.linalg.norm(da) * dq_da <= tol * max(1.0, np.linalg.norm(q_new)):
                break
        else:
            raise ConvergenceError(
                f"implicit step at t = {t:.6g} s did not converge in {max_iterations} Newton iterations; "
                "reduce dt or check that the applied forces are finite"
            )
        q, v, a = scheme.step(q, v, a, acc, acc_new, dt)
        acc = acc_new
        keep(k)
        if progress is not None:
            progress(t)
    return DynamicSolution(np.array(rows_t), np.array(rows_q), np.array(rows_v), np.array(rows_a), iterations)


def _newton_matrix(model: BeamModel, q: NDArray, v: NDArray, dq_da: float, dv_da: float, damping: bool, sparse: bool):
    """dq_da K_t + dv_da C_t assembled once from element matrices (dense or CSR)."""
    e_vec, edot_vec = _vectors(model.mesh, q), _vectors(model.mesh, v)
    A_el = dq_da * element_elastic_tangent(model, e_vec)
    if damping:
        A_el += dq_da * element_damping_stiffness(model, e_vec, edot_vec)
        A_el += dv_da * element_damping_matrix(model, e_vec)
    return assemble_matrix(model.mesh, A_el, sparse)


def kinetic_energy(model: BeamModel, qdot: NDArray) -> NDArray:
    return 0.5 * np.einsum("...a,ab,...b->...", qdot, model.mass_matrix, qdot)


def potential_energy(model: BeamModel, q: NDArray, gravity: bool = True) -> NDArray:
    """Strain energy plus the potential of the constant gravity force, J."""
    U = strain_energy(model, q)
    return U - np.einsum("...a,a->...", q, model.gravity_force) if gravity else U
