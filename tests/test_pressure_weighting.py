"""The compliance-weighted pressure fit: W = S K^-1 is what it says, and the pressure it picks bends
the body (nonlinear statics, solved independently) closer to the plan than the paper's force norm."""

from types import SimpleNamespace

import numpy as np
import pytest

from msc.pipeline.ancf import Material, Mesh, build_model, clamped_dofs, elastic_forces, elastic_tangent, point_force
from msc.pipeline.integrate import solve_static
from msc.pipeline.artifacts import ActuationForces
from msc.pipeline.ancf import free_dofs
from msc.pipeline.pressure import build_layout, compliance_weighting, pressure_stage

L, H, W = 0.112, 0.015, 0.015
MESH = Mesh.straight(8, L, H, W)
MODEL = build_model(MESH, Material(viscosity_pa_s=1000.0), gravity_m_s2=(0.0, 0.0))
SUPPORT = clamped_dofs(0)
LE = L / 8
SECTION = SimpleNamespace(
    mode="shared", points=[], min_pa=None, max_pa=None, max_rate_pa_s=None, forward_check=False,
    chambers=[SimpleNamespace(x1_start_m=j * LE + 0.1 * LE, x1_end_m=(j + 0.9) * LE, offset_m=H / 4,
                              height_m=0.3 * H, line="main", polygon_m=None) for j in range(8)],
)
LAYOUT = build_layout(MESH, SECTION)


def _static(p: float, extra=None) -> np.ndarray:
    return solve_static(MODEL, SUPPORT, load=extra, pressures_pa=[p], chamber_blocks=LAYOUT.element_blocks,
                        gravity=False, load_steps=4).q


def _hold(q_target: np.ndarray) -> ActuationForces:
    """The generalized force that holds q_target at rest: Q_ca = -Q_k(q_target) (gravity off)."""
    q = np.repeat(q_target[None], 2, axis=0)
    zero = np.zeros_like(q)
    act = -elastic_forces(MODEL, q)
    act[:, SUPPORT] = 0.0
    return ActuationForces(np.array([0.0, 1.0]), q, zero, zero, np.setdiff1d(np.arange(MESH.n_dof), SUPPORT),
                           SUPPORT, act[:, free_dofs(MESH.n_dof, SUPPORT)], np.zeros((2, 6)), act, True)


def _node_error(q: np.ndarray, q_target: np.ndarray) -> float:
    d = (q - q_target).reshape(-1, 6)[:, :2]
    return float(np.linalg.norm(d, axis=1).max())


def test_weighting_is_the_position_rows_of_the_inverse_stiffness():
    q = _static(3e4)[None]
    free = free_dofs(MESH.n_dof, SUPPORT)
    Wt = compliance_weighting(MODEL, q, free)[0]
    K_inv = np.linalg.inv(np.asarray(elastic_tangent(MODEL, q[0]))[np.ix_(free, free)])
    positions = np.flatnonzero(free % 6 < 2)
    np.testing.assert_allclose(Wt, K_inv[positions], rtol=1e-9, atol=1e-12 * np.abs(K_inv).max())


def test_a_shape_made_by_pressure_alone_gives_back_that_pressure_in_both_norms():
    q_target = _static(4e4)
    for weighting in ("euclidean", "compliance"):
        p = pressure_stage(MODEL, SUPPORT, _hold(q_target), SimpleNamespace(**vars(SECTION), weighting=weighting))
        assert p.pressures_pa[:, 0] == pytest.approx(4e4, rel=1e-6)


def test_compliance_fit_bends_the_body_closer_to_a_shape_pressure_cannot_make_exactly():
    # target: 40 kPa plus a tip force that no chamber pressure can produce
    q_target = _static(4e4, extra=point_force(MESH, L, 0.0, [0.0, -0.02]))
    act = _hold(q_target)
    fits = {w: pressure_stage(MODEL, SUPPORT, act, SimpleNamespace(**vars(SECTION), weighting=w)).pressures_pa[0, 0]
            for w in ("euclidean", "compliance")}
    error = {w: _node_error(_static(p), q_target) for w, p in fits.items()}
    assert error["compliance"] < 0.8 * error["euclidean"]
    # and it is (close to) the best single pressure for the shape: neighbours do no better
    p = fits["compliance"]
    for factor in (0.9, 1.1):
        assert error["compliance"] <= _node_error(_static(factor * p), q_target) * 1.02
