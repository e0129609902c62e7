"""Static proof of the planar ANCF beam against independent references: Euler-Bernoulli beam
theory and the known Poisson-locking limits (slender cantilever), a scikit-fem plane-stress solution
of the paper's stubby beam (tests/fem_reference.py), and a solve_bvp elastica (tests/elastica.py)."""

from __future__ import annotations

import numpy as np
import pytest

from elastica import cantilever_tip
from fem_reference import BeamProblem, tip_displacement
from msc.pipeline.integrate import solve_static
from msc.pipeline.ancf import (
    Material,
    Mesh,
    build_model,
    clamped_dofs,
    elastic_tangent,
    node_dofs,
    point_force,
)

E_PA = 1.2e6


# --- slender linear cantilever: convergence and Poisson locking (docs/element.md, Poisson locking) ----------------
def linear_tip_ratio(n: int, material: Material, length=1.0, height=0.01, width=0.015) -> float:
    """delta / delta_EB for a centreline tip load, linearized at the reference (K(e_o) u = F)."""
    mesh = Mesh.straight(n, length, height, width)
    model = build_model(mesh, material)
    P = 1e-6
    F = point_force(mesh, length, 0.0, (0.0, P))
    free = np.setdiff1d(np.arange(mesh.n_dof), clamped_dofs(0))
    K = elastic_tangent(model, mesh.reference)
    u = np.linalg.solve(K[np.ix_(free, free)], F[free])
    tip_v = u[np.searchsorted(free, node_dofs(n, "position")[1])]
    EI = material.youngs_modulus_pa * width * height**3 / 12.0
    return tip_v / (P * length**3 / (3.0 * EI))


def plane_stress_limit(nu):
    return 1.0 - nu**2


def plane_strain_limit(nu):
    return (1.0 + nu) * (1.0 - 2.0 * nu) / (1.0 - nu)


LOCKING_CASES = {
    # id: (material, converged ratio D-limit)
    "nu0": (Material(poissons_ratio=0.0, poisson_split=False), 1.0),
    "stress-nu0.3-plain": (Material(poissons_ratio=0.3, poisson_split=False), plane_stress_limit(0.3)),
    "stress-nu0.495-plain": (Material(poissons_ratio=0.495, poisson_split=False), plane_stress_limit(0.495)),
    "strain-nu0.3-plain": (
        Material(poissons_ratio=0.3, law="plane_strain", poisson_split=False),
        plane_strain_limit(0.3),
    ),
    "strain-nu0.495-plain": (
        Material(poissons_ratio=0.495, law="plane_strain", poisson_split=False),
        plane_strain_limit(0.495),
    ),
    "stress-nu0.3-split": (Material(poissons_ratio=0.3), 1.0),
    "stress-nu0.495-split": (Material(poissons_ratio=0.495), 1.0),
    "strain-nu0.3-split": (Material(poissons_ratio=0.3, law="plane_strain"), 1.0),
    "strain-nu0.495-split": (Material(poissons_ratio=0.495, law="plane_strain"), 1.0),
}


@pytest.mark.parametrize("n", [1, 2, 4, 8], ids=lambda n: f"n{n}")
@pytest.mark.parametrize("case", list(LOCKING_CASES), ids=list(LOCKING_CASES))
def test_slender_cantilever_convergence_and_locking(case, n):
    """delta/delta_EB = limit * (1 - 1/(4 n^2)) + shear: the linear r_x2 makes the curvature
    constant per element (the 1 - 1/(4n^2) factor, exact for nu = 0); plain GCM Poisson-locks at
    D11/E (1 - nu^2 plane stress, (1+nu)(1-2nu)/(1-nu) plane strain); the split removes the lock.
    The Timoshenko shear term 3EI/(G A L^2) (shear factor 1, as D uses G) is 5e-5..7.5e-5 at
    L/h = 100; it matters only next to the 34x stiffer locked plane-strain bending (0.25 %)."""
    material, limit = LOCKING_CASES[case]
    ratio = linear_tip_ratio(n, material)
    shear = (0.01 / 1.0) ** 2 * material.youngs_modulus_pa / (4.0 * material.shear_modulus_pa)
    assert ratio == pytest.approx(limit * (1.0 - 1.0 / (4.0 * n**2)) + shear, rel=1e-3)
    if limit == 1.0:  # the brief's criterion without the shear term: within 0.1 % of 1 - 1/(4n^2)
        assert ratio == pytest.approx(1.0 - 1.0 / (4.0 * n**2), rel=1e-3)


# --- the paper's beam vs the 2D plane-stress FE reference ----------------------------------------------
PAPER = dict(length_m=0.5, height_m=0.2, width_m=0.015)
FE_MESH = (40, 16)  # biquadratic quads; within ~0.1 % of the converged value (docs/element.md)
LOADS = {
    "self-weight": (BeamProblem(gravity_m_s2=9.81, tip_load_n=0.0), True, 0.0),
    "tip-0.01N": (BeamProblem(gravity_m_s2=0.0, tip_load_n=0.01), False, 0.01),
}


def ancf_tip_deflection(n: int, material: Material, gravity: bool, tip_load_n: float) -> float:
    mesh = Mesh.straight(n, 0.5, 0.2, 0.015)
    model = build_model(mesh, material)
    load = point_force(mesh, 0.5, 0.0, (0.0, -tip_load_n)) if tip_load_n else None
    sol = solve_static(model, clamped_dofs(0), load=load, gravity=gravity, load_steps=2)
    tip_y = node_dofs(n, "position")[1]
    return sol.q[tip_y] - mesh.reference[tip_y]


@pytest.mark.parametrize("n", [8, 16], ids=lambda n: f"n{n}")
@pytest.mark.parametrize("load", list(LOADS), ids=list(LOADS))
def test_paper_beam_poisson_split_matches_plane_stress_fe(load, n):
    """Nonlinear statics, same continuum (SVK, plane stress, clamped root section) as the FE
    reference; tip centreline vertical displacement within 2 % (measured: 8 el 1.3 % / 0.6 %,
    16 el 0.8 % / 0.2 % for self-weight / tip load)."""
    problem, gravity, tip_load = LOADS[load]
    reference = tip_displacement(problem, *FE_MESH, nonlinear=True)[1]
    ancf = ancf_tip_deflection(n, Material(), gravity, tip_load)
    assert ancf == pytest.approx(reference, rel=0.02)


def test_paper_beam_plain_gcm_is_poisson_locked():
    """The documented error of plain GCM for the paper's beam: ~22 % too stiff in plane stress (the
    1 - nu^2 = 0.755 lock of slender beams, slightly relieved by the deep section)."""
    reference = tip_displacement(LOADS["self-weight"][0], *FE_MESH, nonlinear=True)[1]
    ratio = ancf_tip_deflection(16, Material(poisson_split=False), True, 0.0) / reference
    assert 0.755 < ratio < 0.80


# --- large-deflection elastica (Bisshopp-Drucker, tests/elastica.py) ---------------------------------------------------------
@pytest.mark.parametrize("k", [1.0, 2.0, 5.0, 10.0], ids=lambda k: f"k{k:g}")
def test_own_elastica_matches_published_table(k):
    table = {1.0: (0.05643, 0.30172, 0.46135), 2.0: (0.16064, 0.49346, 0.78175),
             5.0: (0.38763, 0.71379, 1.21537), 10.0: (0.55500, 0.81061, 1.43029)}
    np.testing.assert_allclose(cantilever_tip(k), table[k], atol=6e-6)


@pytest.mark.parametrize("n", [16, 32], ids=lambda n: f"n{n}")
@pytest.mark.parametrize("k", [1.0, 2.0, 5.0, 10.0], ids=lambda k: f"k{k:g}")
def test_large_deflection_elastica(k, n):
    """Fixed-direction tip load at the tip centreline, nu = 0, L/h = 40 (shear and stretch
    flexibility ~3e-4 of the deflection), curvature-thickness locking small at n >= 16:
    u/L, v/L and the tip angle (direction of r_x1) within 1 % of the inextensible elastica."""
    length, height, width = 1.0, 0.025, 0.015
    mesh = Mesh.straight(n, length, height, width)
    material = Material(poissons_ratio=0.0, poisson_split=False)
    model = build_model(mesh, material)
    EI = E_PA * width * height**3 / 12.0
    load = point_force(mesh, length, 0.0, (0.0, k * EI / length**2))
    sol = solve_static(model, clamped_dofs(0), load=load, gravity=False, load_steps=int(k) // 2 + 1)
    x, y, rx1, rx2 = sol.q[6 * n : 6 * n + 4]
    u_ref, v_ref, theta_ref = cantilever_tip(k)
    assert (length - x) / length == pytest.approx(u_ref, rel=0.01)
    assert y / length == pytest.approx(v_ref, rel=0.01)
    assert np.arctan2(rx2, rx1) == pytest.approx(theta_ref, rel=0.01)
