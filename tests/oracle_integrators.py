"""The Python integrators that the compiled ones replaced, kept only here as test oracles.

``integrate_python``: generalized-alpha (Arnold & Bruls form) with FULL Newton (the Newton matrix
rebuilt at every iteration from the einsum element tangents and the complex-step damping stiffness of
pipeline.ancf.forces) and an arbitrary Python force callback. ``reduced_python``: the modified-Newton
loop of the partially constrained inverse with the same refresh rule as the compiled loop. Neither
shares code with pipeline.integrate beyond the element's reference kernels, so agreement checks the
compiled loops, their analytic tangents and their banded factorization.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from msc.pipeline.ancf.forces import (
    _vectors,
    damping_forces,
    element_damping_matrix,
    element_damping_stiffness,
    element_elastic_forces,
    element_elastic_tangent,
    elastic_forces,
)
from msc.pipeline.ancf.mesh import assemble_matrix, assemble_vector, free_dofs
from msc.pipeline.errors import ConvergenceError


def alpha_parameters(rho_inf: float):
    am = (2.0 * rho_inf - 1.0) / (rho_inf + 1.0)
    af = rho_inf / (rho_inf + 1.0)
    gamma = 0.5 + af - am
    beta = 0.25 * (gamma + 0.5) ** 2
    return am, af, beta, gamma


def alpha_step(params, q, v, a, acc, acc_new, dt):
    am, af, beta, gamma = params
    a_new = ((1.0 - af) * acc_new + af * acc - am * a) / (1.0 - am)
    return q + dt * v + dt * dt * ((0.5 - beta) * a + beta * a_new), v + dt * ((1.0 - gamma) * a + gamma * a_new), a_new


def newton_matrix(model, q, v, dq_da, dv_da, damping):
    """M + dq_da (K_k + K_v) + dv_da C_d from the reference element kernels (dense)."""
    e, ed = _vectors(model.mesh, q), _vectors(model.mesh, v)
    A = dq_da * element_elastic_tangent(model, e)
    if damping:
        A = A + dq_da * element_damping_stiffness(model, e, ed) + dv_da * element_damping_matrix(model, e)
    return model.mass_matrix + assemble_matrix(model.mesh, A, sparse=False)


def integrate_python(model, q0, v0, t_end, dt, fixed_dofs, force_fn=None, damping=True, gravity=True, rho_inf=0.5,
                     tol=1e-10, max_iterations=20):
    """Full-Newton generalized-alpha; force_fn(t, q, v) -> (Q, dQ/dq or None). Returns (t, q, v, acc)."""
    params = alpha_parameters(rho_inf)
    am, af, beta, gamma = params
    scale = (1.0 - af) / (1.0 - am)
    dq_da, dv_da = dt * dt * beta * scale, dt * gamma * scale
    n_steps = int(round(t_end / dt))
    free = free_dofs(model.n_dof, fixed_dofs)
    M = model.mass_matrix

    def forces(t, q, v):
        mesh = model.mesh
        e = _vectors(mesh, q)
        Q = assemble_vector(mesh, element_elastic_forces(model, e))
        if damping:
            Q = Q + damping_forces(model, q, v)
        if gravity:
            Q = Q + model.gravity_force
        J = None
        if force_fn is not None:
            Qe, J = force_fn(t, q, v)
            Q = Q + Qe
        return Q, J

    q, v = np.array(q0, float), np.array(v0, float)
    v[np.setdiff1d(np.arange(model.n_dof), free)] = 0.0
    acc = np.zeros(model.n_dof)
    acc[free] = np.linalg.solve(M[np.ix_(free, free)], forces(0.0, q, v)[0][free])
    a = acc.copy()
    T, Q_, V_, A_ = [0.0], [q.copy()], [v.copy()], [acc.copy()]
    for k in range(1, n_steps + 1):
        t = k * dt
        acc_new = acc.copy()
        for _ in range(max_iterations):
            qn, vn, _ = alpha_step(params, q, v, a, acc, acc_new, dt)
            Q, J = forces(t, qn, vn)
            r = (M @ acc_new - Q)[free]
            A = newton_matrix(model, qn, vn, dq_da, dv_da, damping)
            if J is not None:
                A = A - dq_da * (J.toarray() if hasattr(J, "toarray") else J)
            da = -np.linalg.solve(A[np.ix_(free, free)], r)
            acc_new[free] += da
            if np.linalg.norm(da) * dq_da <= tol * max(1.0, np.linalg.norm(qn)):
                break
        else:
            raise ConvergenceError(f"oracle: step at t = {t} did not converge")
        q, v, a = alpha_step(params, q, v, a, acc, acc_new, dt)
        acc = acc_new
        T.append(t), Q_.append(q.copy()), V_.append(v.copy()), A_.append(acc.copy())
    return np.array(T), np.array(Q_), np.array(V_), np.array(A_)


def reduced_python(model, dofs, f, fd, fdd, support_dofs, grid, rho_inf=0.5, tol=1e-10, max_iterations=30,
                   damping=True, refresh_ratio=0.5):
    """Modified-Newton generalized-alpha on the free dofs with the prescribed dofs from the tables
    (n_steps + 1, n_c); the Newton matrix is refreshed on slow contraction exactly as the compiled
    loop does. Returns (q, v, acc) full rows on the grid and the factorization count."""
    params = alpha_parameters(rho_inf)
    am, af, beta, gamma = params
    dt = grid[1] - grid[0]
    scale = (1.0 - af) / (1.0 - am)
    dq_da, dv_da = dt * dt * beta * scale, dt * gamma * scale
    n_dof = model.n_dof
    free = free_dofs(n_dof, dofs, support_dofs)
    M = model.mass_matrix
    q_full = np.array(model.mesh.reference, float)
    v_full = np.zeros(n_dof)
    acc_full = np.zeros(n_dof)

    def set_state(k, x, v, acc):
        q_full[dofs], v_full[dofs], acc_full[dofs] = f[k], fd[k], fdd[k]
        q_full[free], v_full[free], acc_full[free] = x, v, acc

    def residual():
        Q = elastic_forces(model, q_full) + model.gravity_force
        if damping:
            Q = Q + damping_forces(model, q_full, v_full)
        return (M @ acc_full - Q)[free]

    x, v = q_full[free].copy(), np.zeros(len(free))
    set_state(0, x, v, 0.0)
    acc = np.linalg.solve(M[np.ix_(free, free)], -residual())
    set_state(0, x, v, acc)
    a = acc.copy()
    tol_abs = tol * max(1.0, np.linalg.norm(q_full))  # the compiled loop's: |q0| of the full coordinates
    rows = [(q_full.copy(), v_full.copy(), acc_full.copy())]
    lu, factorizations = None, 0
    for k in range(1, len(grid)):
        acc_new = acc.copy()
        prev, fresh = np.inf, False
        for it in range(max_iterations):
            xn, vn, _ = alpha_step(params, x, v, a, acc, acc_new, dt)
            set_state(k, xn, vn, acc_new)
            r = residual()
            if lu is None:
                A = newton_matrix(model, q_full, v_full, dq_da, dv_da, damping)[np.ix_(free, free)]
                lu, fresh, factorizations = sla.lu_factor(A), True, factorizations + 1
            da = -sla.lu_solve(lu, r)
            step = np.linalg.norm(da) * dq_da
            if not fresh and (not np.isfinite(step) or (it >= 1 and step > refresh_ratio * prev)):
                A = newton_matrix(model, q_full, v_full, dq_da, dv_da, damping)[np.ix_(free, free)]
                lu, fresh, factorizations = sla.lu_factor(A), True, factorizations + 1
                da = -sla.lu_solve(lu, r)
                step = np.linalg.norm(da) * dq_da
            acc_new = acc_new + da
            prev = step
            if step <= tol_abs:
                break
        else:
            raise ConvergenceError(f"oracle: reduced step {k} did not converge")
        x, v, a = alpha_step(params, x, v, a, acc, acc_new, dt)
        acc = acc_new
        set_state(k, x, v, acc)
        rows.append((q_full.copy(), v_full.copy(), acc_full.copy()))
    q, vv, aa = (np.array([r[i] for r in rows]) for i in range(3))
    return q, vv, aa, factorizations
