"""The compiled force loops (pipeline/ancf/compiled.py) equal the reference einsum element kernels."""

import numpy as np
import pytest

from msc.pipeline.ancf import Material, Mesh, build_model, damping_forces, elastic_forces
from msc.pipeline.ancf.forces import _vectors, element_damping_forces, element_elastic_forces, inertia_forces
from msc.pipeline.ancf.mesh import assemble_vector

CASES = {
    "tapered-split-bulk": (Mesh.tapered(5, 0.5, 0.2, 0.1, 0.015), Material(bulk_viscosity_pa_s=5e3)),
    "straight-plain-strain": (Mesh.straight(3, 0.5, 0.2, 0.015), Material(law="plane_strain", poisson_split=False)),
}


@pytest.mark.parametrize("case", CASES, ids=list(CASES))
@pytest.mark.parametrize("n_samples", [1, 70])  # 70 samples: the threaded kernels
def test_compiled_forces_equal_reference_kernels(case, n_samples):
    mesh, material = CASES[case]
    model = build_model(mesh, material)
    rng = np.random.default_rng(1)
    q = mesh.reference + 0.02 * rng.standard_normal((n_samples, model.n_dof))
    v = rng.standard_normal((n_samples, model.n_dof))
    e, ed = _vectors(mesh, q), _vectors(mesh, v)
    ref_k = assemble_vector(mesh, element_elastic_forces(model, e))
    ref_v = assemble_vector(mesh, element_damping_forces(model, e, ed))
    scale = np.abs(ref_k).max() + np.abs(ref_v).max()
    np.testing.assert_allclose(elastic_forces(model, q), ref_k, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(damping_forces(model, q, v), ref_v, rtol=0, atol=1e-10 * scale)
    # a single configuration takes the same path
    np.testing.assert_allclose(elastic_forces(model, q[0]), ref_k[0], rtol=0, atol=1e-10 * scale)


def test_inertia_forces_equal_dense_mass_product():
    model = build_model(Mesh.tapered(6, 0.5, 0.2, 0.1, 0.015), Material())
    a = np.random.default_rng(2).standard_normal((7, model.n_dof))
    np.testing.assert_allclose(inertia_forces(model, a), a @ model.mass_matrix, rtol=1e-13, atol=1e-13)


# --- the fused one-pass kernel (forces.internal_forces) ----------------------------------------------
from dataclasses import replace  # noqa: E402

from msc.pipeline.ancf.forces import build_quadrature, fused_layout, internal_forces  # noqa: E402
from msc.pipeline.dynamics import applied_forces_batch  # noqa: E402

FUSED_CASES = {
    "straight-split-stress": (Mesh.straight(4, 0.5, 0.2, 0.015), Material()),
    "straight-split-strain": (Mesh.straight(4, 0.5, 0.2, 0.015), Material(law="plane_strain")),
    "straight-plain-stress": (Mesh.straight(3, 0.5, 0.2, 0.015), Material(poisson_split=False)),
    "tapered-plain-strain-bulk": (
        Mesh.tapered(5, 0.5, 0.2, 0.1, 0.015),
        Material(law="plane_strain", poisson_split=False, bulk_viscosity_pa_s=5e3),
    ),
    "tapered-split-bulk": (Mesh.tapered(5, 0.5, 0.2, 0.1, 0.015), Material(bulk_viscosity_pa_s=5e3)),
}


def _states(mesh, n_samples, seed=3):
    """Bent and stretched states with small noise (det F > 0.4) and generic velocities."""
    rng = np.random.default_rng(seed)
    q = mesh.reference + 5e-3 * rng.standard_normal((n_samples, mesh.n_dof))
    q[:, 1::6] += 0.05 * (mesh.node_x1 / mesh.length_m) ** 2  # bend the centre line
    q[:, 2::6] *= 1.01  # stretch r_x1
    return q, rng.standard_normal(q.shape)


@pytest.mark.parametrize("case", FUSED_CASES, ids=list(FUSED_CASES))
@pytest.mark.parametrize("n_samples", [1, 70])  # 70 samples: the threaded kernels
def test_fused_internal_forces_equal_reference_kernels(case, n_samples):
    mesh, material = FUSED_CASES[case]
    model = build_model(mesh, material)
    assert model.fused_layout is not None  # the rules line up: the one-pass kernel is used
    q, v = _states(mesh, n_samples)
    e, ed = _vectors(mesh, q), _vectors(mesh, v)
    ref_k = assemble_vector(mesh, element_elastic_forces(model, e))
    ref_v = assemble_vector(mesh, element_damping_forces(model, e, ed))
    scale = np.abs(ref_k).max() + np.abs(ref_v).max()
    np.testing.assert_allclose(internal_forces(model, q, v), ref_k + ref_v, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(internal_forces(model, q, None), ref_k, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(elastic_forces(model, q), ref_k, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(damping_forces(model, q, v), ref_v, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(internal_forces(model, q[0], v[0]), ref_k[0] + ref_v[0], rtol=0, atol=1e-10 * scale)
    Q_e = applied_forces_batch(model, q, v)
    np.testing.assert_allclose(Q_e, ref_k + ref_v + model.gravity_force, rtol=0, atol=1e-10 * scale)


def test_fused_kernel_falls_back_when_rules_do_not_line_up():
    """A Poisson part on 4 x 1 points (not the middle points of the 5 x 3 rule) uses the separate kernels."""
    mesh = Mesh.tapered(4, 0.5, 0.2, 0.1, 0.015)
    model = build_model(mesh, Material())
    (D0, full), (Dv, _) = model.elastic_parts
    for other in (build_quadrature(mesh, 4, 1), build_quadrature(mesh, 5, 2)):
        parts = ((D0, full), (Dv, other))
        assert fused_layout(mesh, full, parts) is None
        odd = replace(model, elastic_parts=parts, fused_layout=None)
        q, v = _states(mesh, 3)
        e, ed = _vectors(mesh, q), _vectors(mesh, v)
        ref = assemble_vector(mesh, element_elastic_forces(odd, e) + element_damping_forces(odd, e, ed))
        np.testing.assert_allclose(internal_forces(odd, q, v), ref, rtol=0, atol=1e-10 * np.abs(ref).max())


def test_fused_internal_forces_vanish_for_rigid_motion():
    """Rigid rotation of the reference with a rigid angular velocity: no strain, no strain rate."""
    mesh = Mesh.tapered(6, 0.5, 0.2, 0.1, 0.015)
    model = build_model(mesh, Material(bulk_viscosity_pa_s=5e3))
    angles, omega = np.linspace(0.0, 2.0, 80), 3.0
    c, s = np.cos(angles)[:, None, None], np.sin(angles)[:, None, None]
    pairs = mesh.reference.reshape(-1, 2)  # every dof pair (position or gradient) rotates the same way
    R = np.concatenate([np.concatenate([c, -s], 2), np.concatenate([s, c], 2)], 1)  # (n, 2, 2)
    q = np.einsum("nij,kj->nki", R, pairs).reshape(len(angles), -1) + 0.1 * (np.arange(mesh.n_dof) % 6 < 2)
    q_rot = np.einsum("nij,kj->nki", R, pairs)
    v = (omega * np.stack([-q_rot[..., 1], q_rot[..., 0]], -1)).reshape(len(angles), -1)  # omega x r
    Q_scale = np.abs(internal_forces(model, mesh.reference + 0.01 * mesh.reference, None)).max()
    assert np.abs(internal_forces(model, q, v)).max() < 1e-9 * Q_scale


def test_inertia_forces_single_configuration():
    model = build_model(Mesh.straight(5, 0.5, 0.2, 0.015), Material())
    a = np.random.default_rng(4).standard_normal(model.n_dof)
    np.testing.assert_allclose(inertia_forces(model, a), model.mass_matrix @ a, rtol=1e-13, atol=1e-13)
