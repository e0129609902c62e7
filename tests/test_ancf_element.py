"""Element-level proof of the planar ANCF beam (pipeline.ancf): shape functions, mass and gravity in
closed form (docs/element.md), patch tests, finite-difference checks of every Jacobian,
and the invariants of Navier-Stokes damping. References are closed forms and invariants, never
today's output of the code."""

from __future__ import annotations

import numpy as np
import pytest

from msc.pipeline.ancf import (
    Material,
    Mesh,
    build_model,
    damping_forces,
    damping_matrix,
    damping_stiffness,
    dissipation_power,
    elastic_forces,
    elastic_tangent,
    shape_functions,
    shape_gradients,
    shape_matrix,
)

L, H, W = 0.5, 0.2, 0.015  # the paper's beam (Sect. 9)
RHO = 1130.0
RNG_SEED = 20210713


# --- helpers ------------------------------------------------------------------------------------
def curved_mesh(n_el: int = 4, radius_m: float = 0.4) -> Mesh:
    """Circular arc of arc length L as the stress-free reference: r on the arc, r_x the unit
    tangent (x1 is arc length), r_y the unit inward normal, so J_o is a rotation."""
    x1 = np.linspace(0.0, L, n_el + 1)
    phi = x1 / radius_m
    e = np.zeros((n_el + 1, 6))
    e[:, 0], e[:, 1] = radius_m * np.sin(phi), radius_m * (1.0 - np.cos(phi))
    e[:, 2], e[:, 3] = np.cos(phi), np.sin(phi)
    e[:, 4], e[:, 5] = -np.sin(phi), np.cos(phi)
    return Mesh(n_el, L, H, W, e.ravel())


MESHES = {
    "straight": lambda n=4: Mesh.straight(n, L, H, W),
    "tapered": lambda n=4: Mesh.tapered(n, L, 0.2, 0.175, W),
    "curved": lambda n=4: curved_mesh(n),
}


def rigid_motion(mesh: Mesh, q: np.ndarray, angle: float, shift) -> np.ndarray:
    """Finite rigid motion of a configuration: positions R r + c, gradients R r_x, R r_y."""
    R = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    v = q.reshape(mesh.n_nodes, 3, 2) @ R.T
    v[:, 0] += np.asarray(shift)
    return v.ravel()


def rigid_velocity(mesh: Mesh, q: np.ndarray, omega: float, v_c) -> np.ndarray:
    """Rigid velocity field at configuration q: r' = omega x r + v_c, gradients' = omega x gradients."""
    Wm = np.array([[0.0, -omega], [omega, 0.0]])
    v = q.reshape(mesh.n_nodes, 3, 2) @ Wm.T
    v[:, 0] += np.asarray(v_c)
    return v.ravel()


def deformed(mesh: Mesh, amplitude: float = 0.05, seed: int = RNG_SEED) -> np.ndarray:
    """A generic finitely deformed configuration: the reference bent, rotated and perturbed."""
    rng = np.random.default_rng(seed)
    q = rigid_motion(mesh, mesh.reference, 0.4, (0.01, -0.02))
    return q + amplitude * rng.standard_normal(mesh.n_dof) * np.tile([H, H, 1, 1, 1, 1], mesh.n_nodes)


def central_difference(fun, x: np.ndarray, step: float) -> np.ndarray:
    """d fun / d x by central differences, all columns in one batched call; (n_out, n_in)."""
    steps = step * np.eye(x.size)
    return ((fun(x + steps) - fun(x - steps)) / (2.0 * step)).T


def rel_err(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(b)))


# --- shape functions ----------------------------------------------------------------------------
LE = 0.0625
POINTS = np.random.default_rng(1).uniform([0.0, -H / 2], [LE, H / 2], size=(50, 2))


def test_partition_of_unity_and_paper_identities():
    """s1 + s4 = 1, s2 + s4 l + s5 = xi l and s3 + s6 = eta l (paper, after Eq. 14)."""
    s = shape_functions(POINTS[:, 0], POINTS[:, 1], LE)
    np.testing.assert_allclose(s[:, 0] + s[:, 3], 1.0, atol=1e-14)
    np.testing.assert_allclose(s[:, 1] + s[:, 3] * LE + s[:, 4], POINTS[:, 0], atol=1e-14)
    np.testing.assert_allclose(s[:, 2] + s[:, 5], POINTS[:, 1], atol=1e-14)


def test_shape_matrix_interpolates_rigid_fields_exactly():
    """S e reproduces any affine field r = c + A x when e holds its nodal values and gradients."""
    c, A = np.array([0.3, -0.1]), np.array([[1.2, -0.4], [0.5, 0.9]])
    nodes = np.array([[0.0, 0.0], [LE, 0.0]])
    e = np.concatenate([np.concatenate([c + A @ x, A[:, 0], A[:, 1]]) for x in nodes])
    S = shape_matrix(shape_functions(POINTS[:, 0], POINTS[:, 1], LE))  # (n, 2, 12)
    np.testing.assert_allclose(S @ e, c + POINTS @ A.T, atol=1e-14)


def test_nodality():
    """At node 1 (x1 = 0) and node 2 (x1 = l): S e = r + x2 r_x2, dS/dx1 e = r_x1 on the centreline,
    dS/dx2 e = r_x2 (the nodal coordinates are what their names say)."""
    e = np.random.default_rng(2).standard_normal(12)
    for node, x1 in enumerate((0.0, LE)):
        r, r_x, r_y = e[6 * node : 6 * node + 2], e[6 * node + 2 : 6 * node + 4], e[6 * node + 4 : 6 * node + 6]
        for x2 in (-H / 2, 0.0, 0.07):
            S = shape_matrix(shape_functions(x1, x2, LE))
            np.testing.assert_allclose(S @ e, r + x2 * r_y, atol=1e-14)
            dS = shape_gradients(x1, x2, LE)  # (6, 2)
            np.testing.assert_allclose(shape_matrix(dS[:, 1]) @ e, r_y, atol=1e-14)
        np.testing.assert_allclose(shape_matrix(shape_gradients(x1, 0.0, LE)[:, 0]) @ e, r_x, atol=1e-14)


def test_shape_gradients_match_central_differences():
    h = 1e-6
    x1, x2 = POINTS[:, 0], POINTS[:, 1]
    fd1 = (shape_functions(x1 + h, x2, LE) - shape_functions(x1 - h, x2, LE)) / (2 * h)
    fd2 = (shape_functions(x1, x2 + h, LE) - shape_functions(x1, x2 - h, LE)) / (2 * h)
    g = shape_gradients(x1, x2, LE)
    np.testing.assert_allclose(g[..., 0], fd1, atol=1e-8)
    np.testing.assert_allclose(g[..., 1], fd2, atol=1e-8)


# --- mass and gravity in closed form (closed forms, docs/element.md) -----------------------------------
def straight_mass_bar(l: float, h: float, w: float) -> np.ndarray:
    A = w * h
    m = np.array(
        [
            [13 / 35, 11 * l / 210, 0, 9 / 70, -13 * l / 420, 0],
            [11 * l / 210, l**2 / 105, 0, 13 * l / 420, -(l**2) / 140, 0],
            [0, 0, h**2 / 36, 0, 0, h**2 / 72],
            [9 / 70, 13 * l / 420, 0, 13 / 35, -11 * l / 210, 0],
            [-13 * l / 420, -(l**2) / 140, 0, -11 * l / 210, l**2 / 105, 0],
            [0, 0, h**2 / 72, 0, 0, h**2 / 36],
        ]
    )
    return RHO * A * l * m


def tapered_mass_bar(l: float, h1: float, h2: float, w: float) -> np.ndarray:
    c, Hp = RHO * w, h1  # the parametric height H is the root height
    m = np.zeros((6, 6))
    m[0, 0] = c * l * (10 * h1 + 3 * h2) / 35
    m[0, 1] = c * l**2 * (15 * h1 + 7 * h2) / 420
    m[0, 3] = 9 * c * l * (h1 + h2) / 140
    m[0, 4] = -c * l**2 * (7 * h1 + 6 * h2) / 420
    m[1, 1] = c * l**3 * (5 * h1 + 3 * h2) / 840
    m[1, 3] = c * l**2 * (6 * h1 + 7 * h2) / 420
    m[1, 4] = -c * l**3 * (h1 + h2) / 280
    m[3, 3] = c * l * (3 * h1 + 10 * h2) / 35
    m[3, 4] = -c * l**2 * (7 * h1 + 15 * h2) / 420
    m[4, 4] = c * l**3 * (3 * h1 + 5 * h2) / 840
    m[2, 2] = c * l * Hp**2 * (3 * h1 + h2) / 144
    m[2, 5] = c * l * Hp**2 * (h1 + h2) / 144
    m[5, 5] = c * l * Hp**2 * (h1 + 3 * h2) / 144
    return m + np.triu(m, 1).T


@pytest.mark.parametrize(
    "mesh, expected",
    [
        (Mesh.straight(1, 0.0625, H, W), straight_mass_bar(0.0625, H, W)),
        (Mesh.tapered(1, 0.0625, 0.2, 0.175, W), tapered_mass_bar(0.0625, 0.2, 0.175, W)),
        (Mesh.tapered(1, 0.5, 0.2, 0.05, W), tapered_mass_bar(0.5, 0.2, 0.05, W)),
    ],
    ids=["straight", "taper-0.2-0.175", "taper-0.2-0.05"],
)
def test_element_mass_matrix_closed_form(mesh, expected):
    """M = M_bar (x) I2 with dof order a = 2k + i (x/y interleaved)."""
    M = build_model(mesh, Material(density_kg_m3=RHO)).mass_matrix
    np.testing.assert_allclose(M, np.kron(expected, np.eye(2)), rtol=1e-12, atol=1e-14 * np.abs(expected).max())


@pytest.mark.parametrize(
    "mesh, mass",
    [(Mesh.straight(8, L, H, W), RHO * L * H * W), (Mesh.tapered(8, L, 0.2, 0.175, W), RHO * W * L * 0.375 / 2)],
    ids=["straight", "tapered"],
)
def test_total_mass_and_gravity(mesh, mass):
    g = np.array([0.3, -9.81])
    model = build_model(mesh, Material(density_kg_m3=RHO), gravity_m_s2=g)
    for axis in (0, 1):
        translation = np.zeros(mesh.n_dof)
        translation[axis::6] = 1.0
        assert translation @ model.mass_matrix @ translation == pytest.approx(mass, rel=1e-13)
        assert translation @ model.gravity_force == pytest.approx(mass * g[axis], rel=1e-13)


@pytest.mark.parametrize("taper", [(0.2, 0.2), (0.2, 0.175)], ids=["straight", "tapered"])
def test_element_gravity_vector_closed_form(taper):
    l, (h1, h2), g = 0.0625, taper, np.array([0.3, -9.81])
    mesh = Mesh.tapered(1, l, h1, h2, W)
    model = build_model(mesh, Material(density_kg_m3=RHO), gravity_m_s2=g)
    c = RHO * W * l
    coeff = c * np.array(
        [(7 * h1 + 3 * h2) / 20, l * (3 * h1 + 2 * h2) / 60, 0, (3 * h1 + 7 * h2) / 20, -l * (2 * h1 + 3 * h2) / 60, 0]
    )
    np.testing.assert_allclose(model.gravity_force, np.kron(coeff, g), rtol=1e-12, atol=1e-15)


# --- patch tests ----------------------------------------------------------------------------------
MATERIALS = {
    "stress-split": Material(),
    "stress-plain": Material(poisson_split=False),
    "strain-split": Material(law="plane_strain"),
    "strain-plain": Material(law="plane_strain", poisson_split=False),
    "stress-bulkvisc": Material(bulk_viscosity_pa_s=2e4),
}


@pytest.mark.parametrize("geometry", list(MESHES), ids=list(MESHES))
@pytest.mark.parametrize("material", list(MATERIALS.values()), ids=list(MATERIALS))
def test_zero_force_at_reference_and_under_finite_rigid_motion(geometry, material):
    """Q_k = 0 and Q_v = 0 at the stress-free e_o and after a finite rigid motion (0.7 rad and a
    shift), with a rigid velocity as qdot. Scale: E A (a strain of one)."""
    mesh = MESHES[geometry](8)
    model = build_model(mesh, material)
    scale = material.youngs_modulus_pa * H * W
    moved = rigid_motion(mesh, mesh.reference, 0.7, (0.3, -1.2))
    for q in (mesh.reference, moved):
        assert np.abs(elastic_forces(model, q)).max() < 1e-12 * scale
        qdot = rigid_velocity(mesh, q, 2.5, (0.4, -0.9))
        # viscous scale: mu * A * (1/s) with omega = 2.5 1/s
        assert np.abs(damping_forces(model, q, qdot)).max() < 1e-12 * material.viscosity_pa_s * H * W * 2.5
    assert np.abs(damping_forces(model, moved, np.zeros(mesh.n_dof))).max() == 0.0


@pytest.mark.parametrize("geometry", list(MESHES), ids=list(MESHES))
def test_reference_tangent_has_exactly_three_rigid_modes(geometry):
    mesh = MESHES[geometry](8)
    K = elastic_tangent(build_model(mesh, Material()), mesh.reference)
    eig = np.linalg.eigvalsh(0.5 * (K + K.T))
    assert np.all(np.abs(eig[:3]) < 1e-9 * eig[-1])
    assert eig[3] > 1e-8 * eig[-1]


@pytest.mark.parametrize("split", [True, False], ids=["split", "plain"])
def test_homogeneous_stretch_gives_analytic_end_forces(split):
    """F = diag(1.05, b) with b such that S22 = 0 (plane stress): the only nonzero nodal forces are
    the axial end forces -/+ P11 A on the root/tip position x-dofs; P11 = F11 E E11 (the uniaxial closed form:
    193.725 N for the paper's beam)."""
    material = Material(poisson_split=split)
    E, nu = material.youngs_modulus_pa, material.poissons_ratio
    lam1 = 1.05
    E11 = 0.5 * (lam1**2 - 1.0)
    b = np.sqrt(1.0 - 2.0 * nu * E11)  # E22 = -nu E11  <=>  S22 = 0
    P11 = lam1 * E * E11
    mesh = Mesh.straight(8, L, H, W)
    v = mesh.reference.reshape(-1, 3, 2).copy()
    v[:, 0, 0] *= lam1
    v[:, 1] = (lam1, 0.0)
    v[:, 2] = (0.0, b)
    Q = elastic_forces(build_model(mesh, material), v.ravel())
    expected = np.zeros(mesh.n_dof)
    expected[0], expected[-6] = P11 * H * W, -P11 * H * W
    assert P11 * H * W == pytest.approx(193.725, rel=1e-12)
    np.testing.assert_allclose(Q, expected, atol=1e-10 * P11 * H * W)


# --- Jacobians vs central finite differences ---------------------------------------------------------
JACOBIAN_CASES = [
    ("straight", "stress-split"),
    ("straight", "stress-plain"),
    ("straight", "strain-split"),
    ("straight", "strain-plain"),
    ("tapered", "stress-split"),
    ("tapered", "strain-plain"),
    ("curved", "stress-split"),
    ("straight", "stress-bulkvisc"),
    ("tapered", "stress-bulkvisc"),
]
JACOBIAN_IDS = [f"{g}-{m}" for g, m in JACOBIAN_CASES]


@pytest.mark.parametrize("geometry, material", JACOBIAN_CASES, ids=JACOBIAN_IDS)
def test_elastic_tangent_matches_central_differences(geometry, material):
    mesh = MESHES[geometry](3)
    model = build_model(mesh, MATERIALS[material])
    q = deformed(mesh)
    K = elastic_tangent(model, q)
    K_fd = -central_difference(lambda x: elastic_forces(model, x), q, 1e-6)
    assert rel_err(K, K_fd) < 1e-7
    if material.endswith("plain") or material.endswith("split"):
        np.testing.assert_allclose(K, K.T, atol=1e-10 * np.abs(K).max())  # hyperelastic: symmetric


@pytest.mark.parametrize("geometry, material", JACOBIAN_CASES, ids=JACOBIAN_IDS)
def test_damping_jacobians_match_central_differences(geometry, material):
    mesh = MESHES[geometry](3)
    model = build_model(mesh, MATERIALS[material])
    q = deformed(mesh)
    qdot = np.random.default_rng(3).standard_normal(mesh.n_dof)
    C = damping_matrix(model, q)
    C_fd = -central_difference(lambda v: damping_forces(model, q, v), qdot, 1e-3)  # Q_v is linear in qdot
    assert rel_err(C, C_fd) < 1e-9
    np.testing.assert_allclose(C, C.T, atol=1e-10 * np.abs(C).max())
    Kv = damping_stiffness(model, q, qdot)
    Kv_fd = -central_difference(lambda x: damping_forces(model, x, qdot), q, 1e-6)
    assert rel_err(Kv, Kv_fd) < 1e-7


def test_sparse_and_dense_jacobians_agree():
    mesh = Mesh.straight(4, L, H, W)
    model = build_model(mesh, Material(bulk_viscosity_pa_s=1e4))
    q, v = deformed(mesh), np.random.default_rng(4).standard_normal(mesh.n_dof)
    for fn, args in ((elastic_tangent, (q,)), (damping_matrix, (q,)), (damping_stiffness, (q, v))):
        sparse, dense = fn(model, *args, sparse=True), fn(model, *args, sparse=False)
        np.testing.assert_allclose(sparse.toarray(), dense, rtol=1e-13, atol=1e-9)


# --- damping invariants (Navier-Stokes damping, paper Sect. 9: rigid motion dissipates nothing) -------------
@pytest.mark.parametrize("geometry", ["straight", "tapered"], ids=["straight", "tapered"])
@pytest.mark.parametrize("bulk", [0.0, 2e4], ids=["mu", "mu+lambda_v"])
def test_damping_invariants(geometry, bulk):
    mesh = MESHES[geometry](4)
    model = build_model(mesh, Material(bulk_viscosity_pa_s=bulk))
    q = deformed(mesh)
    scale = model.material.viscosity_pa_s * H * W
    # a rigid velocity at a deformed state dissipates nothing and produces no force
    assert np.abs(damping_forces(model, q, rigid_velocity(mesh, q, -1.7, (0.2, 0.5)))).max() < 1e-11 * scale
    # dissipation is non-negative for any velocity (batched over 500 random velocities)
    rng = np.random.default_rng(5)
    velocities = rng.standard_normal((500, mesh.n_dof))
    power = dissipation_power(model, q, velocities)
    assert np.all(power >= 0.0) and power.max() > 0.0
    # linear in qdot
    v1, v2 = velocities[0], velocities[1]
    np.testing.assert_allclose(
        damping_forces(model, q, 2.0 * v1 - 0.5 * v2),
        2.0 * damping_forces(model, q, v1) - 0.5 * damping_forces(model, q, v2),
        atol=1e-10 * np.abs(damping_forces(model, q, v1)).max(),
    )
    # batched call equals per-configuration calls
    np.testing.assert_allclose(damping_forces(model, q, velocities[:3])[2], damping_forces(model, q, velocities[2]))
