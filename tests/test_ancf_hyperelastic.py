"""The incompressible plane-stress Neo-Hookean and Mooney-Rivlin laws against independent references:
the energy they derive from (forces = -dU/dq by central differences), finite differences of the forces
(tangent), the analytic uniaxial stretch of an incompressible strip, the small-strain limit (SVK plane
stress with nu = 0.5), rigid motions, locking (slender cantilever against Euler-Bernoulli) and the
compiled kernels against the numpy reference."""

from __future__ import annotations

import numpy as np
import pytest

from msc.pipeline.ancf import Material, Mesh, build_model, clamped_dofs, elastic_forces, node_dofs, point_force, strain_energy
from msc.pipeline.ancf.compiled import element_tangents
from msc.pipeline.ancf.forces import _vectors, assemble_vector, element_elastic_forces, element_elastic_tangent
from msc.pipeline.ancf.mesh import assemble_matrix
from msc.pipeline.integrate import solve_static

LAWS = {
    "neo_hookean-split": Material(law="neo_hookean"),
    "mooney_rivlin-split": Material(law="mooney_rivlin", mooney_c01_fraction=0.3),
    "mooney_rivlin-plain": Material(law="mooney_rivlin", mooney_c01_fraction=0.3, poisson_split=False),
}
MESH = Mesh.straight(4, 0.112, 0.015, 0.015)


def bent(mesh: Mesh, seed: int = 0) -> np.ndarray:
    """A large-strain state: 10 % stretch, a bend, noise."""
    rng = np.random.default_rng(seed)
    q = mesh.reference + 3e-3 * rng.standard_normal(mesh.n_dof)
    q[1::6] += 0.03 * (mesh.node_x1 / mesh.length_m) ** 2
    q[2::6] *= 1.1
    return q


def reference_forces(model, q):
    return assemble_vector(model.mesh, element_elastic_forces(model, _vectors(model.mesh, q)))


@pytest.mark.parametrize("case", LAWS, ids=list(LAWS))
def test_forces_are_minus_the_energy_gradient_and_the_tangent_their_derivative(case):
    model = build_model(MESH, LAWS[case])
    q = bent(MESH)
    Q = reference_forces(model, q)
    h = 1e-7
    eye = np.eye(MESH.n_dof)
    grad = np.array([(strain_energy(model, q + h * d) - strain_energy(model, q - h * d)) / (2 * h) for d in eye])
    assert np.abs(Q + grad).max() < 1e-8 * np.abs(Q).max()
    K = assemble_matrix(MESH, element_elastic_tangent(model, _vectors(MESH, q)), sparse=False)
    K_fd = np.stack([-(reference_forces(model, q + h * d) - reference_forces(model, q - h * d)) / (2 * h) for d in eye], 1)
    assert np.abs(K - K_fd).max() < 1e-8 * np.abs(K).max()
    # the compiled kernels equal the numpy reference
    assert np.abs(elastic_forces(model, q) - Q).max() < 1e-13 * np.abs(Q).max()
    K_c = assemble_matrix(MESH, element_tangents(q, None, model.fused_layout), sparse=False)
    assert np.abs(K_c - K).max() < 1e-13 * np.abs(K).max()


@pytest.mark.parametrize("stretch", [1.3, 0.8, 2.0])
@pytest.mark.parametrize("split", [True, False])
@pytest.mark.parametrize("c01", [0.0, 0.3])
def test_uniaxial_stretch_of_an_incompressible_strip_gives_the_analytic_force(stretch, split, c01):
    """F = diag(lambda, lambda^-1/2) (both lateral directions free): the nominal stress is
    2 (C10 + C01 / lambda) (lambda - lambda^-2) (Neo-Hookean: mu (lambda - lambda^-2)), the interior
    nodes are in equilibrium, the ends carry -+P11 A."""
    material = Material(law="mooney_rivlin" if c01 else "neo_hookean", poisson_split=split, mooney_c01_fraction=c01)
    model = build_model(MESH, material)
    q = MESH.reference.copy().reshape(-1, 6)
    q[:, 0] *= stretch
    q[:, 2], q[:, 5] = stretch, stretch ** -0.5
    Q = elastic_forces(model, q.ravel()).reshape(-1, 6)
    c10, c01_pa = material.mooney_constants()
    P11_A = 2 * (c10 + c01_pa / stretch) * (stretch - stretch ** -2) * MESH.height_m * MESH.width_m
    assert Q[-1, 0] == pytest.approx(-P11_A, rel=1e-12) and Q[0, 0] == pytest.approx(P11_A, rel=1e-12)
    assert np.abs(Q[1:-1]).max() < 1e-10 * abs(P11_A)


@pytest.mark.parametrize("law", ["neo_hookean", "mooney_rivlin"])
def test_small_strain_limit_is_plane_stress_svk_with_nu_one_half(law):
    """The difference to SVK (nu = 0.5, E = 3 mu) falls in proportion to the strain (first order)."""
    rng = np.random.default_rng(1)
    d = rng.standard_normal(MESH.n_dof)
    mr = build_model(MESH, Material(law=law, mooney_c01_fraction=0.4 if law == "mooney_rivlin" else 0.0))
    svk = build_model(MESH, Material(law="plane_stress", poissons_ratio=0.5 - 1e-13))
    rel = []
    for amplitude in (1e-6, 1e-7):
        q = MESH.reference + amplitude * d
        a, b = elastic_forces(mr, q), elastic_forces(svk, q)
        rel.append(np.abs(a - b).max() / np.abs(b).max())
    assert rel[0] < 1e-3 and 8.0 < rel[0] / rel[1] < 12.0


def test_rigid_motion_gives_no_force():
    model = build_model(Mesh.tapered(5, 0.5, 0.2, 0.1, 0.015), Material(law="mooney_rivlin", mooney_c01_fraction=0.2))
    mesh = model.mesh
    c, s = np.cos(0.9), np.sin(0.9)
    pairs = mesh.reference.reshape(-1, 2) @ np.array([[c, s], [-s, c]])
    q = pairs.ravel() + 0.05 * (np.arange(mesh.n_dof) % 6 < 2)
    scale = np.abs(elastic_forces(model, 1.01 * mesh.reference)).max()
    assert np.abs(elastic_forces(model, q)).max() < 1e-10 * scale


def test_the_split_removes_poisson_locking_for_neo_hookean_too():
    """Slender cantilever (L/h = 100), small tip load: with the split the tip deflection follows
    Euler-Bernoulli with E = 3 mu to the element's 1 - 1/(4 n^2); without it the body locks at 1 - nu^2."""
    length, height, width, n = 1.0, 0.01, 0.015, 16
    mesh = Mesh.straight(n, length, height, width)
    P = 1e-4
    EI = 1.2e6 * width * height**3 / 12.0
    delta_eb = P * length**3 / (3 * EI)
    ratios = {}
    for split in (True, False):
        model = build_model(mesh, Material(law="neo_hookean", poisson_split=split), gravity_m_s2=(0.0, 0.0))
        load = point_force(mesh, length, 0.0, (0.0, -P))
        q = solve_static(model, clamped_dofs(0), load=load, gravity=False, load_steps=1).q
        ratios[split] = -q[node_dofs(n, "position")[1]] / delta_eb
    assert ratios[True] == pytest.approx(1.0 - 1.0 / (4 * n**2), rel=2e-3)
    assert ratios[False] == pytest.approx(0.75, rel=5e-3)  # 1 - nu^2 with nu = 0.5


def test_neo_hookean_stiffens_against_svk_in_a_large_compressive_bend():
    """SVK softens unphysically in compression; at a strong pressure-free tip-load bend the
    Neo-Hookean actuator deflects less than SVK with nu = 0.5 (same small-strain stiffness)."""
    mesh = Mesh.straight(16, 0.112, 0.015, 0.015)
    load = point_force(mesh, mesh.length_m, 0.0, (0.0, -1.2))
    tips = {}
    for law, kwargs in (("neo_hookean", {}), ("plane_stress", {"poissons_ratio": 0.5 - 1e-13})):
        model = build_model(mesh, Material(law=law, **kwargs), gravity_m_s2=(0.0, 0.0))
        q = solve_static(model, clamped_dofs(0), load=load, gravity=False, load_steps=20).q
        tips[law] = -q[node_dofs(16, "position")[1]]
    assert tips["neo_hookean"] < tips["plane_stress"]
    assert tips["neo_hookean"] > 0.3 * mesh.length_m  # a large bend, not the linear regime
