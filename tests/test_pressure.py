"""Pressure kernels (paper Sect. 6, 8): Nanson chamber and face forces, equipollence, least squares.

References are independent of pipeline/pressure.py: the shoelace area of the deformed cavity sampled
densely with position_at, the literal Eq. 30 integrand J n / sqrt(n^T F F^T n) evaluated pointwise,
rigid-body virtual displacements, central finite differences, and scipy's lsq_linear.
"""

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from msc.pipeline.ancf import Mesh, point_force, position_at
from msc.pipeline.ancf.shapes import gauss_legendre, shape_functions, shape_gradients, shape_matrix
from msc.pipeline.pressure import (
    bounded_pressures,
    chamber_matrix,
    face_patch_matrix,
    least_squares_pressures,
    polygon_area,
    rectangle_polygon,
    relative_residual,
)

MESH = Mesh.straight(4, 0.5, 0.2, 0.015)
TAPER = Mesh.tapered(4, 0.5, 0.2, 0.1, 0.015)
# a cavity across the border of elements 1 and 2 (x1 = 0.125), above the centreline
RECT = rectangle_polygon(0.08, 0.20, 0.04, 0.05)
# a non-convex pentagon spanning three elements, given clockwise on purpose
PENTAGON = np.array([[0.10, -0.06], [0.16, 0.02], [0.26, 0.07], [0.33, -0.02], [0.22, -0.03]])[::-1]


def deformed(mesh, seed=0, amplitude=0.02):
    """A large, smooth-ish deformation: a bend of 0.6 rad along the body plus random noise."""
    rng = np.random.default_rng(seed)
    q = mesh.reference.copy().reshape(mesh.n_nodes, 6)
    theta = 0.6 * mesh.node_x1 / mesh.length_m
    c, s = np.cos(theta), np.sin(theta)
    rot = lambda v: np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]], 1)
    q[:, 0:2], q[:, 2:4], q[:, 4:6] = rot(q[:, 0:2]), rot(q[:, 2:4]), rot(q[:, 4:6])
    return q.ravel() + amplitude * rng.standard_normal(mesh.n_dof)


def sampled_area(mesh, q, polygon, n=3000):
    """Shoelace area of the deformed cavity boundary sampled densely (independent of the kernels)."""
    pts = []
    for i in range(len(polygon)):
        a, b = polygon[i], polygon[(i + 1) % len(polygon)]
        t = np.linspace(0.0, 1.0, n, endpoint=False)[:, None]
        pts.append(a + t * (b - a))
    pts = np.concatenate(pts)
    return polygon_area(position_at(mesh, q, pts[:, 0], pts[:, 1]))


def rigid_modes(mesh, q):
    """Virtual translations along x, y and a virtual rotation about the origin of configuration q."""
    tx = np.zeros(mesh.n_dof)
    tx[0::6] = 1.0
    ty = np.zeros(mesh.n_dof)
    ty[1::6] = 1.0
    v = q.reshape(-1, 2)  # every vector coordinate (positions and gradients) rotates
    rot = np.stack([-v[:, 1], v[:, 0]], 1).ravel()
    return tx, ty, rot


def literal_nanson(mesh, q, segments, outward_of, traction_sign, n_gauss=6):
    """Eq. 30 term by term: int S^T (J n / sqrt(n^T F F^T n)) w dS_o, F = dr/dx, pointwise.

    segments: straight material pieces, each inside one element (split by the caller);
    outward_of(tangent) gives the reference normal n_o; traction = traction_sign * p * n.
    """
    l = mesh.element_length_m
    Q = np.zeros(mesh.n_dof)
    t, wt = gauss_legendre(n_gauss, 0.0, 1.0)
    for a, b in segments:
        a, b = np.asarray(a, float), np.asarray(b, float)
        el = min(int(np.floor(0.5 * (a[0] + b[0]) / l)), mesh.n_elements - 1)
        e = q[6 * el: 6 * el + 12]
        tangent = (b - a) / np.linalg.norm(b - a)
        n_o = outward_of(tangent)
        for tg, wg in zip(t, wt):
            x = a + tg * (b - a)
            s = shape_functions(x[0] - el * l, x[1], l)
            G = shape_gradients(x[0] - el * l, x[1], l)  # (6, 2)
            F = np.einsum("ki,kI->iI", e.reshape(6, 2), G)
            J = np.linalg.det(F)
            n = np.linalg.solve(F.T, n_o)
            n /= np.linalg.norm(n)
            da_dA = J / np.sqrt(n @ F @ F.T @ n)
            S = shape_matrix(s)
            Q[6 * el: 6 * el + 12] += traction_sign * S.T @ n * da_dA * mesh.width_m * wg * np.linalg.norm(b - a)
    return Q


def split(mesh, a, b):
    xs = [a[0]] + [x for x in mesh.node_x1 if min(a[0], b[0]) < x < max(a[0], b[0])] + [b[0]]
    xs = sorted(xs, reverse=bool(b[0] < a[0]))
    a, b = np.asarray(a, float), np.asarray(b, float)
    pts = [a + (x - a[0]) / (b[0] - a[0]) * (b - a) if b[0] != a[0] else a for x in xs]
    if b[0] == a[0]:
        return [(a, b)]
    return [(pts[i], pts[i + 1]) for i in range(len(pts) - 1)]


# --- Nanson chamber force ------------------------------------------------------------------------
@pytest.mark.parametrize("mesh", [MESH, TAPER], ids=["straight", "tapered"])
@pytest.mark.parametrize("polygon", [RECT, PENTAGON], ids=["rectangle", "pentagon"])
def test_chamber_force_is_p_w_times_area_derivative(mesh, polygon):
    """Q_p = p w dA/dq: central differences of the shoelace area of the densely sampled cavity."""
    q = deformed(mesh)
    C = chamber_matrix(mesh, polygon) @ q
    h = 1e-6
    grad = np.array([(sampled_area(mesh, q + h * d, polygon) - sampled_area(mesh, q - h * d, polygon)) / (2 * h)
                     for d in np.eye(mesh.n_dof)])
    np.testing.assert_allclose(C, mesh.width_m * grad, atol=1e-6 * np.abs(C).max())
    assert np.abs(C).max() > 0


def test_chamber_area_is_the_quadratic_form_and_virtual_work_matches():
    """A = q^T K q / (2w) exactly (K symmetric), and p dV = Q_p . de to second order in de."""
    q = deformed(MESH, seed=3)
    K = chamber_matrix(MESH, RECT).toarray()
    np.testing.assert_allclose(K, K.T, rtol=0, atol=1e-12 * np.abs(K).max())
    w = MESH.width_m
    np.testing.assert_allclose(0.5 * q @ K @ q / w, sampled_area(MESH, q, RECT), rtol=1e-6)
    assert np.isclose(0.5 * MESH.reference @ K @ MESH.reference / w, polygon_area(RECT), rtol=1e-12)
    p = 2.5e4
    de = 1e-5 * np.random.default_rng(1).standard_normal(MESH.n_dof)
    dV = w * (sampled_area(MESH, q + de, RECT) - sampled_area(MESH, q, RECT))
    work = p * (K @ q) @ de
    assert abs(p * dV - work) < 1e-3 * abs(work)


@pytest.mark.parametrize("polygon", [RECT, PENTAGON], ids=["rectangle", "pentagon"])
def test_chamber_force_is_orthogonal_to_rigid_motions(polygon):
    """Zero resultant and zero moment (a closed chamber is an internal load)."""
    q = deformed(TAPER, seed=2)
    C = chamber_matrix(TAPER, polygon) @ q
    for mode in rigid_modes(TAPER, q):
        assert abs(C @ mode) < 1e-12 * np.abs(C).max() * np.abs(mode).max() * 10


@pytest.mark.parametrize("polygon", [RECT, PENTAGON], ids=["rectangle", "pentagon"])
def test_chamber_closed_form_matches_literal_equation_30(polygon):
    """The closed form equals Eq. 30 evaluated pointwise with Nanson's J n / sqrt(n^T F F^T n)."""
    q = deformed(TAPER, seed=4)
    poly = polygon if polygon_area(polygon) > 0 else polygon[::-1]
    pieces = [p for i in range(len(poly)) for p in split(TAPER, poly[i], poly[(i + 1) % len(poly)])]
    right = lambda t: np.array([t[1], -t[0]])  # outward normal of a counter-clockwise cavity
    literal = literal_nanson(TAPER, q, pieces, right, +1.0)
    np.testing.assert_allclose(chamber_matrix(TAPER, polygon) @ q, literal, atol=1e-12 * np.abs(literal).max())


# --- face pressure (open boundary): follower load ------------------------------------------------
@pytest.mark.parametrize("face", ["top", "bottom"])
def test_face_pressure_matches_eq30_and_its_follower_jacobian(face):
    """Literal Eq. 30 on one face (traction -p n_out) and its Jacobian by central differences."""
    x2 = 0.1 if face == "top" else -0.1
    a, b = (0.05, x2), (0.40, x2)
    pieces = split(MESH, a, b)
    outward = (lambda t: np.array([-t[1], t[0]])) if face == "top" else (lambda t: np.array([t[1], -t[0]]))
    K = face_patch_matrix(MESH, face, 0.05, 0.40).toarray()
    q = deformed(MESH, seed=5)
    literal = lambda q: literal_nanson(MESH, q, pieces, outward, -1.0)
    np.testing.assert_allclose(K @ q, literal(q), atol=1e-12 * np.abs(K @ q).max())
    h = 1e-6
    fd = np.stack([(literal(q + h * d) - literal(q - h * d)) / (2 * h) for d in np.eye(MESH.n_dof)], axis=1)
    np.testing.assert_allclose(K, fd, atol=1e-7 * np.abs(K).max())
    assert np.abs(K - K.T).max() > 1e-3 * np.abs(K).max()  # a follower load: not symmetric


def test_face_pressure_resultant_on_the_straight_body():
    """A uniform pressure p on the top face of the straight body: resultant -p w len in y, no x part."""
    K = face_patch_matrix(MESH, "top", 0.1, 0.3)
    Q = 1e4 * (K @ MESH.reference)
    assert np.isclose(Q[1::6].sum(), -1e4 * MESH.width_m * 0.2, rtol=1e-12)
    assert abs(Q[0::6].sum()) < 1e-12


# --- equipollence (Eq. 11, 15) -------------------------------------------------------------------
def rigid_configuration(mesh, R, theta):
    c, s = np.cos(theta), np.sin(theta)
    q = np.zeros((mesh.n_nodes, 6))
    q[:, 0] = R[0] + c * mesh.node_x1
    q[:, 1] = R[1] + s * mesh.node_x1
    q[:, 2:4] = [c, s]
    q[:, 4:6] = [-s, c]
    return q.ravel()


@pytest.mark.parametrize("kind", ["rigid", "deformed"])
def test_point_force_is_equipollent(kind):
    """Same resultant (sum over position dofs) and same moment (virtual rotation) as the point force."""
    F = np.array([3.0, -7.0])
    x1, x2 = 0.3, -0.07
    Q = point_force(MESH, x1, x2, F)
    q = rigid_configuration(MESH, (0.2, -0.1), 0.7) if kind == "rigid" else deformed(MESH, seed=6)
    r_P = position_at(MESH, q, [x1], [x2])[0]
    tx, ty, rot = rigid_modes(MESH, q)
    assert np.isclose(Q @ tx, F[0]) and np.isclose(Q @ ty, F[1])
    assert np.isclose(Q[0::6].sum(), F[0]) and np.isclose(Q[1::6].sum(), F[1])
    moment = r_P[0] * F[1] - r_P[1] * F[0]
    assert np.isclose(Q @ rot, moment, rtol=1e-12)


def test_equation_15_moment_about_the_first_node_of_the_element():
    """Eq. 15: the moment about node 1 of the element is F^T [[-s, -c], [c, -s]] [xi l, eta l]."""
    theta, R = 0.4, np.array([0.1, 0.2])
    mesh = Mesh.straight(1, 0.2, 0.05, 0.01)
    q = rigid_configuration(mesh, R, theta)
    F, x1, x2 = np.array([1.5, 2.0]), 0.13, 0.02
    Q = point_force(mesh, x1, x2, F)
    # virtual rotation about node 1: positions rotate about R, gradients rotate about the origin
    pos = q.reshape(-1, 6)
    d = np.zeros_like(pos)
    d[:, 0:2] = np.stack([-(pos[:, 1] - R[1]), pos[:, 0] - R[0]], 1)
    d[:, 2:4] = np.stack([-pos[:, 3], pos[:, 2]], 1)
    d[:, 4:6] = np.stack([-pos[:, 5], pos[:, 4]], 1)
    c, s = np.cos(theta), np.sin(theta)
    eq15 = F @ np.array([[-s, -c], [c, -s]]) @ np.array([x1, x2])
    assert np.isclose(Q @ d.ravel(), eq15, rtol=1e-12)


# --- least squares --------------------------------------------------------------------------------
def face_columns(mesh, q, patches):
    return np.stack([face_patch_matrix(mesh, f, a, b) @ q for f, a, b in patches], axis=-1)


def test_square_system_reproduces_the_force_exactly():
    """n_p = n_d: six face patches on a one-element cantilever (6 free dofs) reproduce any Q_sd."""
    mesh = Mesh.straight(1, 0.2, 0.05, 0.01)
    patches = [("top", 0.0, 0.07), ("top", 0.07, 0.14), ("top", 0.14, 0.2),
               ("bottom", 0.0, 0.05), ("bottom", 0.05, 0.12), ("bottom", 0.12, 0.2)]
    rng = np.random.default_rng(7)
    qs = np.stack([deformed(mesh, seed=k, amplitude=0.003) for k in range(5)])
    beta = np.stack([face_columns(mesh, q, patches)[6:] for q in qs])  # node 1 clamped
    Q = rng.standard_normal((5, 6))
    p = least_squares_pressures(beta, Q)
    res, _ = relative_residual(beta, p, Q)
    assert res.max() < 1e-9
    p_true = rng.standard_normal((5, 6)) * 1e4
    np.testing.assert_allclose(least_squares_pressures(beta, np.einsum("tdc,tc->td", beta, p_true)), p_true, rtol=1e-8)


def test_overdetermined_solution_satisfies_the_normal_equations():
    """n_p < n_d: beta^T (Q - beta p) = 0 (Eq. 29 multiplied by beta^T)."""
    rng = np.random.default_rng(8)
    beta = rng.standard_normal((20, 48, 5))
    Q = rng.standard_normal((20, 48))
    p = least_squares_pressures(beta, Q)
    normal = np.einsum("tdc,td->tc", beta, Q - np.einsum("tdc,tc->td", beta, p))
    assert np.abs(normal).max() < 1e-12 * np.abs(beta).max() * np.abs(Q).max() * 48
    one = least_squares_pressures(beta[:, :, :1], Q)[:, 0]  # the paper's p = Q.C / C.C
    np.testing.assert_allclose(one, np.einsum("td,td->t", Q, beta[:, :, 0]) / np.einsum("td,td->t", beta[:, :, 0], beta[:, :, 0]))


def test_rank_deficient_columns_give_the_minimum_norm_solution():
    rng = np.random.default_rng(9)
    col = rng.standard_normal((3, 10, 1))
    beta = np.concatenate([col, col], axis=2)  # two identical channels
    Q = rng.standard_normal((3, 10))
    p = least_squares_pressures(beta, Q)
    np.testing.assert_allclose(p[:, 0], p[:, 1])
    np.testing.assert_allclose(p.sum(1), least_squares_pressures(col, Q)[:, 0])


def test_bounds_are_respected_and_optimal():
    rng = np.random.default_rng(10)
    beta = rng.standard_normal((30, 12, 3))
    Q = 3.0 * rng.standard_normal((30, 12))
    times = np.linspace(0.0, 0.03, 30)
    p = bounded_pressures(beta, Q, times, min_pa=0.0, max_pa=0.5)
    assert p.min() >= 0.0 and p.max() <= 0.5
    for k in range(30):
        ref = lsq_linear(beta[k], Q[k], bounds=(0.0, 0.5), method="bvls").x
        cost = lambda x: np.sum((beta[k] @ x - Q[k]) ** 2)
        assert cost(p[k]) <= cost(ref) * (1 + 1e-9) + 1e-12
    one = bounded_pressures(beta[:, :, :1], Q, times, min_pa=-0.1, max_pa=0.1)
    np.testing.assert_allclose(one, np.clip(least_squares_pressures(beta[:, :, :1], Q), -0.1, 0.1))


def test_rate_limit_is_respected():
    rng = np.random.default_rng(11)
    beta = rng.standard_normal((50, 12, 2))
    times = np.linspace(0.0, 0.05, 50)
    Q = np.einsum("tdc,tc->td", beta, np.stack([np.sin(200 * times), 1 + (times > 0.02)], 1))
    rate = 250.0  # above the sine's 200 Pa/s, below the step's
    p = bounded_pressures(beta, Q, times, min_pa=None, max_pa=1.6, max_rate_pa_s=rate)
    assert np.all(np.abs(np.diff(p, axis=0)) <= rate * np.diff(times)[:, None] * (1 + 1e-9) + 1e-12)
    assert p.max() <= 1.6
    # where the limit does not bind, the free solution is kept
    free = least_squares_pressures(beta, Q)
    assert np.allclose(p[:5], free[:5], atol=1e-9)
