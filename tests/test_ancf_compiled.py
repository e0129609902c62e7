"""The compiled force loops (pipeline/ancf/compiled.py) equal the reference einsum element kernels."""

import numpy as np
import pytest

from pipeline.ancf import Material, Mesh, build_model, damping_forces, elastic_forces
from pipeline.ancf.forces import _vectors, element_damping_forces, element_elastic_forces, inertia_forces
from pipeline.ancf.mesh import assemble_vector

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
