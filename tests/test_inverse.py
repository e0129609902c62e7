"""Inverse dynamics against independent references: rigid motion, statics, direct multipliers, round trips."""

import numpy as np
import pytest

from msc.pipeline.ancf import (
    Material, Mesh, build_model, clamped_dofs, damping_forces, elastic_forces, point_force,
)
from msc.pipeline.integrate import solve_static
from msc.pipeline.dynamics import (
    InverseOptions, applied_forces_batch, constraint_violations, forward_check, generalized_free_forces,
    integrate_reduced, inverse_dynamics,
)
from msc.pipeline.plan import parse_plan
from msc.pipeline.artifacts import Constraints
from msc.pipeline.trajectory import build_constraints, build_mesh, support_dofs_of

MESH = Mesh.straight(4, 0.5, 0.2, 0.015)


def _law(fn):
    class Law:
        def __call__(self, t):
            return fn(np.asarray(t, float))
    return Law()


def test_rigid_prescribed_motion_needs_exactly_M_qdd():
    """A free beam moved rigidly (rotation + translation), gravity off, damping on: Q_ca = M f''."""
    model = build_model(MESH, Material(), gravity_m_s2=(0.0, 0.0))
    e = MESH.reference.reshape(-1, 6)
    r0, gx, gy = e[:, 0:2], e[:, 2:4], e[:, 4:6]
    w, a, T = 40.0, np.array([3.0, -2.0]), 0.01  # theta = w t^2 / 2, translation a t^2 / 2

    def rot(th):
        c, s = np.cos(th), np.sin(th)
        return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (n_t, 2, 2)

    def law(t):
        th, om, al = 0.5 * w * t**2, w * t, np.full_like(t, w)
        R = rot(th)
        J = np.array([[0.0, -1.0], [1.0, 0.0]])
        out = []
        for order in range(3):
            parts = []
            for vec in (r0, gx, gy):
                Rv = np.einsum("tij,nj->tni", R, vec)
                JRv = np.einsum("ij,tnj->tni", J, Rv)
                if order == 0:
                    x = Rv
                elif order == 1:
                    x = om[:, None, None] * JRv
                else:  # d2/dt2 R v = al J R v - om^2 R v
                    x = al[:, None, None] * JRv - (om**2)[:, None, None] * Rv
                parts.append(x)
            q = np.concatenate(parts, axis=-1)[..., [0, 1, 2, 3, 4, 5]]
            if order == 0:
                q[..., 0:2] += 0.5 * a * t[:, None, None] ** 2
            elif order == 1:
                q[..., 0:2] += a * t[:, None, None]
            else:
                q[..., 0:2] += a
            out.append(q.reshape(len(t), -1))
        return tuple(out)

    dofs = np.arange(MESH.n_dof)
    cons = Constraints(dofs, tuple(map(str, dofs)), T, MESH.reference.copy(), _law(law))
    t = np.linspace(0, T, 11)
    act = inverse_dynamics(model, cons, np.zeros(0, int), t)
    qdd = law(t)[2]
    expected = qdd @ model.mass_matrix
    assert act.fully_constrained
    np.testing.assert_allclose(act.actuation, expected, atol=1e-9 * np.abs(expected).max())
    # and the elastic and damping parts really vanish along the motion
    assert np.abs(applied_forces_batch(model, act.q, act.qdot)).max() < 1e-9 * np.abs(expected).max()


def test_static_shape_held_needs_minus_elastic_minus_gravity():
    """Hold the static solution under a tip load: Q_ca = -Q_k - Q_g = the tip load (statics consistency)."""
    model = build_model(MESH, Material())
    load = point_force(MESH, 0.5, 0.0, [0.0, -200.0])
    fixed = clamped_dofs(0)
    qs = solve_static(model, fixed, load=load, gravity=True).q
    free = np.setdiff1d(np.arange(MESH.n_dof), fixed)
    cons = Constraints(free, tuple(map(str, free)), 0.01, qs.copy(),
                       _law(lambda t: (np.repeat(qs[free][None], len(t), 0), np.zeros((len(t), free.size)), np.zeros((len(t), free.size)))))
    act = inverse_dynamics(model, cons, fixed, np.linspace(0, 0.01, 5))
    np.testing.assert_allclose(act.actuation[:, free], np.repeat(load[free][None], 5, 0), atol=1e-6 * 200)
    np.testing.assert_allclose(act.actuation[0, free], -(elastic_forces(model, qs) + model.gravity_force)[free], atol=1e-9)
    # lambda_m = Q_e at the root; the support pushes on the body with -lambda_m = -(tip load + weight)
    weight = model.gravity_force.reshape(-1, 6)[:, :2].sum(0)
    np.testing.assert_allclose(act.support_reactions[0][:2], np.array([0, -200.0]) + weight, rtol=1e-6, atol=1e-6)


PARTIAL = """\
body: {length_m: 0.5, height_m: 0.2, width_m: 0.015, elements: 4, gravity: true}
motion: {duration_s: 0.01, quarter_circle: {radius_m: 0.25, gradients: none}, profile: PROFILE}
constraints: all_positions
"""


def _setup(text):
    plan = parse_plan(text)
    mesh = build_mesh(plan)
    model = build_model(mesh, Material())
    return model, build_constraints(plan, mesh), support_dofs_of(plan)


def test_partially_constrained_multipliers_equal_a_direct_computation():
    model, cons, sup = _setup(PARTIAL.replace("PROFILE", "minimum_jerk"))
    opts = InverseOptions(time_step_s=1e-4)
    t = np.linspace(0, 0.01, 101)  # on the step grid
    act = inverse_dynamics(model, cons, sup, t, opts)
    assert not act.fully_constrained
    Qe = elastic_forces(model, act.q) + damping_forces(model, act.q, act.qdot) + model.gravity_force
    lam = Qe - act.qddot @ model.mass_matrix
    np.testing.assert_allclose(act.multipliers, lam[:, cons.dofs], atol=1e-9 * np.abs(lam).max())
    np.testing.assert_allclose(act.support_reactions, lam[:, sup], atol=1e-9 * np.abs(lam).max())
    free = np.setdiff1d(np.arange(model.n_dof), np.r_[cons.dofs, sup])
    # the free equations M_ii q_i'' = Q_i - M_id f'' hold at every step (lambda = 0 on free dofs)
    assert np.abs(lam[:, free]).max() < 1e-6 * np.abs(lam).max()
    v = constraint_violations(act, cons)
    assert v == {"position": 0.0, "velocity": 0.0, "acceleration": 0.0}  # coordinate constraints: exact
    assert generalized_free_forces(act).shape == (101, model.n_dof - 6)  # Q_sd, Eq. 19


def test_reduced_integrator_converges_second_order():
    model, cons, sup = _setup(PARTIAL.replace("PROFILE", "minimum_jerk"))
    ends = [integrate_reduced(model, cons, sup, 0.01, InverseOptions(time_step_s=dt)).q[-1] for dt in (4e-4, 2e-4, 1e-4, 5e-5)]
    e1, e2, e3 = (np.abs(ends[i] - ends[-1]).max() for i in range(3))
    assert e1 / e2 > 2.5 and e2 / e3 > 2.5, (e1, e2, e3)


@pytest.mark.parametrize("kind", ["partial", "full"])
def test_round_trip_inverse_then_forward_reproduces_the_motion(kind):
    """Forward with only the supports and Q_ca(t) (pipeline.ancf.integrate, another integrator) tracks."""
    text = PARTIAL.replace("PROFILE", "minimum_jerk")
    if kind == "full":
        text = text.replace("gradients: none", "gradients: follow").replace("all_positions", "positions_and_gradients")
    model, cons, sup = _setup(text)
    opts = InverseOptions(time_step_s=1e-4)
    act = inverse_dynamics(model, cons, sup, np.linspace(0, 0.01, 101), opts)
    rep = forward_check(model, act, sup, opts)
    # minimum jerk is not integrated exactly by generalized-alpha: O(dt^2) error, ~0.02 % of L at 1e-4 s
    assert rep.max_tracking_error_m < 1e-3 * 0.5
    assert rep.max_gradient_error < 2e-3
    assert rep.max_tracking_error_m > 0.0
    assert rep.position_error_m.shape == (101, model.mesh.n_nodes)


def test_forward_check_converges_second_order_when_the_motion_is_not_quadratic():
    """For minimum jerk the forward step matters: the tracking error falls ~ dt^2 (not trivially exact)."""
    text = PARTIAL.replace("PROFILE", "minimum_jerk").replace("gradients: none", "gradients: follow").replace(
        "all_positions", "positions_and_gradients")
    model, cons, sup = _setup(text)
    act = inverse_dynamics(model, cons, sup, np.linspace(0, 0.01, 201))
    errs = [forward_check(model, act, sup, InverseOptions(time_step_s=dt)).max_tracking_error_m for dt in (1e-3, 5e-4)]
    assert errs[1] < errs[0] / 3.0  # second order


# --- the compiled step loop and resampling ---------------------------------------------------------
def test_compiled_step_loop_repeats_the_python_loop_with_matrix_refreshes():
    """The compiled modified-Newton loop (banded LU, analytic tangents) against the Python loop of
    tests/oracle_integrators.py (dense LU, einsum tangents, complex-step damping stiffness) with the
    same refresh rule: the same Newton matrix factorizations (the first matrix and slow-contraction
    refreshes, so the refresh path is exercised), the same states."""
    from oracle_integrators import reduced_python

    model, cons, sup = _setup(PARTIAL.replace("PROFILE", "paper_quadratic"))
    opts = InverseOptions(time_step_s=5e-4)
    seen: list[float] = []
    a = integrate_reduced(model, cons, sup, 0.01, opts, progress=seen.append)
    f, fd, fdd = cons.evaluate(a.t)
    q, qd, qdd, factorizations = reduced_python(model, cons.dofs, f, fd, fdd, sup, a.t, tol=opts.newton_tolerance)
    assert a.matrix_updates == factorizations
    assert factorizations >= 2
    np.testing.assert_allclose(a.q, q, rtol=0, atol=1e-12 * np.abs(q).max())
    np.testing.assert_allclose(a.qdot, qd, rtol=0, atol=1e-11 * np.abs(qd).max())
    np.testing.assert_allclose(a.qddot, qdd, rtol=0, atol=1e-10 * np.abs(qdd).max())
    np.testing.assert_allclose(seen, a.t[1:], rtol=0, atol=0)  # progress once per step, in order


def test_compiled_step_loop_satisfies_the_free_equations_at_the_steps():
    """At every step the converged state solves M_ii q_i'' = Q_i - M_ic f'' (residual from the einsum
    reference forces, independent of the compiled kernel) to the Newton tolerance."""
    model, cons, sup = _setup(PARTIAL.replace("PROFILE", "minimum_jerk"))
    sol = integrate_reduced(model, cons, sup, 0.01, InverseOptions(time_step_s=2e-4))
    free = np.setdiff1d(np.arange(model.n_dof), np.r_[cons.dofs, sup])
    mesh = model.mesh
    from msc.pipeline.ancf.forces import assemble_vector, element_damping_forces, element_elastic_forces, _vectors

    e, ed = _vectors(mesh, sol.q), _vectors(mesh, sol.qdot)
    Q = assemble_vector(mesh, element_elastic_forces(model, e) + element_damping_forces(model, e, ed)) + model.gravity_force
    r = (sol.qddot @ model.mass_matrix - Q)[:, free]
    assert np.abs(r).max() < 1e-7 * np.abs(Q[:, free]).max()


def test_step_loop_reports_non_convergence_with_the_time():
    from msc.pipeline.errors import ConvergenceError

    model, cons, sup = _setup(PARTIAL.replace("PROFILE", "paper_quadratic"))
    with pytest.raises(ConvergenceError, match=r"t = 0\.0005 s did not converge in 1 Newton"):
        integrate_reduced(model, cons, sup, 0.01, InverseOptions(time_step_s=5e-4, max_iterations=1))


@pytest.mark.parametrize("n, kl, ku", [(1, 0, 0), (17, 16, 16), (40, 3, 7), (120, 11, 11)])
def test_band_lu_matches_a_dense_solve_with_pivoting(n, kl, ku):
    """The compiled banded LU (LAPACK gbtf2/gbtrs layout) against numpy's dense solve, on random band
    matrices whose first pivot is tiny (so rows must be interchanged)."""
    from msc.pipeline.integrate.linalg import band_from_dense, band_lu_factor, band_lu_solve

    rng = np.random.default_rng(3)
    i, j = np.indices((n, n))
    A = np.where((j - i <= ku) & (i - j <= kl), rng.normal(size=(n, n)), 0.0)
    A[0, 0] = 1e-9
    b = rng.normal(size=n)
    ab, piv = band_from_dense(A, kl, ku), np.zeros(n, dtype=np.int64)
    assert band_lu_factor(ab, kl, ku, piv) == 0
    x = b.copy()
    band_lu_solve(ab, kl, ku, piv, x)
    np.testing.assert_allclose(A @ x, b, atol=1e-10)
    np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-8, atol=1e-10)


def test_band_lu_reports_a_singular_matrix():
    from msc.pipeline.integrate.linalg import band_from_dense, band_lu_factor

    A = np.diag([1.0, 0.0, 2.0])
    assert band_lu_factor(band_from_dense(A, 1, 1), 1, 1, np.zeros(3, dtype=np.int64)) == 2


def test_hermite_resampling_is_exact_for_quintics_and_matches_the_reference():
    """Quintic Hermite reproduces any quintic (value, first and second derivative) exactly; the compiled
    pass equals the array reference hermite5; on-grid samples copy the grid rows."""
    from msc.pipeline.integrate import tables as compiled
    from msc.pipeline.integrate.tables import hermite5 as _hermite5

    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 0.01, 11)
    coef = rng.normal(size=(6, 4))  # 4 columns, p_j(t) = sum_n c_nj (t / 0.01)^n

    def poly(tt, der):
        s = tt[:, None] / 0.01
        out = 0.0
        for n in range(der, 6):
            fac = np.prod(np.arange(n - der + 1, n + 1)) if der else 1.0
            out = out + coef[n] * fac * s ** (n - der) / 0.01**der
        return out

    X, V, A = poly(t, 0), poly(t, 1), poly(t, 2)
    times = np.sort(np.r_[rng.uniform(0, 0.01, 200), t[3], 0.0, 0.01])
    k = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 2)
    on_grid = np.abs(t[k] - times) <= 1e-14
    cols = np.array([1, 2, 4, 6])
    q, qd, qdd = (np.full((len(times), 7), np.nan) for _ in range(3))
    compiled.hermite5_into(t, X, V, A, times, k, on_grid, cols, q, qd, qdd)
    for got, der in ((q, 0), (qd, 1), (qdd, 2)):
        exact = poly(times, der)
        np.testing.assert_allclose(got[:, cols], exact, rtol=0, atol=1e-9 * np.abs(exact).max())
    assert np.isnan(q[:, [0, 3, 5]]).all()  # other columns untouched
    ref = _hermite5(t[k], t[k + 1], X[k], V[k], A[k], X[k + 1], V[k + 1], A[k + 1], times)
    for got, r in zip((q, qd, qdd), ref):
        r[on_grid] = got[on_grid][:, cols]
        np.testing.assert_allclose(got[:, cols], r, rtol=0, atol=1e-12 * np.abs(r).max())
    np.testing.assert_array_equal(q[on_grid][:, cols], X[k[on_grid]])


def test_compiled_column_helpers_match_numpy():
    """The in-place helpers of the inverse solve's last stage against plain numpy."""
    from msc.pipeline.ancf import compiled
    from msc.pipeline.integrate.tables import max_abs_column_difference

    rng = np.random.default_rng(11)
    model = build_model(MESH, Material())
    qdd = rng.normal(size=(70, MESH.n_dof))  # >= 64 samples: the threaded kernel
    lam = rng.normal(size=qdd.shape)
    expected = lam - qdd @ model.mass_matrix
    compiled.subtract_inertia_into(lam, qdd, model.element_mass_matrices)
    np.testing.assert_allclose(lam, expected, rtol=0, atol=1e-12 * np.abs(expected).max())
    cols = np.array([2, 5, 9])
    f = rng.normal(size=(70, 3))
    q = rng.normal(size=(70, MESH.n_dof))
    assert max_abs_column_difference(q, cols, f) == np.max(np.abs(q[:, cols] - f))
    q[3, 5] = np.nan
    assert np.isnan(max_abs_column_difference(q, cols, f))
