"""Rheonomic constraints: the paper's Tables 1-2, exact time derivatives (finite differences), splines."""

import json

import numpy as np
import pytest

from msc.pipeline.plan import parse_plan
from msc.pipeline.trajectory import build_constraints, build_mesh, node_dofs, profile

BASE = """\
body: {length_m: 0.5, height_m: 0.2, width_m: 0.015, elements: 8}
motion:
  duration_s: 0.01
  quarter_circle: {radius_m: 0.25, gradients: follow}
  profile: PROFILE
"""


def _constraints(text):
    plan = parse_plan(text)
    return build_constraints(plan, build_mesh(plan))


def test_node9_matches_the_papers_tables_1_and_2():
    cons = _constraints(BASE.replace("PROFILE", "paper_quadratic"))
    t = np.array([0.0, 2e-3, 4e-3, 6e-3, 8e-3, 10e-3])
    f = cons.evaluate(t)[0]
    cols = [list(cons.dofs).index(d) for d in node_dofs(8, "all")]
    table2 = np.array([  # paper Table 2 (Table 1 is its first two columns)
        [0.5, 0, 1, 0, 0, 1], [0.49, -0.01, 0.96, -0.04, 0.04, 0.96], [0.46, -0.04, 0.84, -0.16, 0.16, 0.84],
        [0.41, -0.09, 0.64, -0.36, 0.36, 0.64], [0.34, -0.16, 0.36, -0.64, 0.64, 0.36], [0.25, -0.25, 0, -1, 1, 0],
    ])
    np.testing.assert_allclose(f[:, cols], table2, atol=1e-12)


@pytest.mark.parametrize("name", ["paper_quadratic", "minimum_jerk", "cubic"])
def test_time_derivatives_match_central_differences(name):
    cons = _constraints(BASE.replace("PROFILE", name))
    t = np.linspace(5e-4, 9.5e-3, 7)
    h = 1e-7
    f, fd, fdd = cons.evaluate(t)
    fp, fm = cons.evaluate(t + h)[0], cons.evaluate(t - h)[0]
    scale = np.abs(fd).max()
    np.testing.assert_allclose((fp - fm) / (2 * h), fd, atol=1e-7 * scale)
    np.testing.assert_allclose(cons.evaluate(t + h)[1] - cons.evaluate(t - h)[1], 2 * h * fdd, atol=1e-7 * h * np.abs(fdd).max() + 1e-12)
    # rest at the start; the motion holds after T
    assert np.allclose(cons.evaluate([0.0])[1], 0.0)
    f_after, fd_after, fdd_after = cons.evaluate([0.02])
    np.testing.assert_allclose(f_after, cons.evaluate([0.01])[0])
    assert np.allclose(fd_after, 0) and np.allclose(fdd_after, 0)


def test_profiles_end_conditions():
    t = np.array([0.0, 1.0])
    p, dp, ddp = profile("minimum_jerk", t, 1.0)
    assert np.allclose(p, [0, 1]) and np.allclose(dp, 0) and np.allclose(ddp, 0)
    p, dp, ddp = profile("paper_quadratic", t, 1.0)
    assert np.allclose(p, [0, 1]) and np.allclose(dp, [0, 2]) and np.allclose(ddp, 2)


@pytest.mark.parametrize("interpolation", ["polar", "cartesian"])
def test_keyframes_quintic_spline_interpolates_rest_to_rest(tmp_path, interpolation):
    plan0 = parse_plan(BASE.replace("PROFILE", "paper_quadratic"))
    mesh = build_mesh(plan0)
    arc = build_constraints(plan0, mesh)
    times = np.array([0.0, 3e-3, 6e-3, 10e-3])
    q = np.repeat(mesh.reference[None], 4, 0)
    q[:, arc.dofs] = arc.evaluate(times)[0]
    shapes = {"times_s": times.tolist(), "q": q.tolist(), "n_elements": 8, "length_m": 0.5, "height_m": 0.2}
    (tmp_path / "shapes.json").write_text(json.dumps(shapes))
    text = BASE.replace("quarter_circle: {radius_m: 0.25, gradients: follow}",
                        f"keyframes: {{shapes: shapes.json, interpolation: {interpolation}}}")
    plan = parse_plan(text.replace("PROFILE", "paper_quadratic"), tmp_path / "plan.yaml")
    cons = build_constraints(plan, mesh)
    f, fd, fdd = cons.evaluate(times)  # keyframes at the photos' times by default (here already 0 .. duration_s)
    np.testing.assert_allclose(cons.evaluate(times)[0], q[:, cons.dofs], atol=1e-12)
    np.testing.assert_allclose(cons.keyframes.times_s, times, rtol=0, atol=1e-15)
    assert "photos' times" in cons.keyframes.time_source
    assert np.abs(fd[[0, -1]]).max() < 1e-9 and np.abs(fdd[[0, -1]]).max() < 1e-6  # clamped ends
    t = np.linspace(1e-3, 9e-3, 5)
    h = 1e-7
    np.testing.assert_allclose((cons.evaluate(t + h)[0] - cons.evaluate(t - h)[0]) / (2 * h), cons.evaluate(t)[1],
                               atol=1e-6 * np.abs(cons.evaluate(t)[1]).max())
    np.testing.assert_allclose((cons.evaluate(t + h)[1] - cons.evaluate(t - h)[1]) / (2 * h), cons.evaluate(t)[2],
                               atol=1e-5 * np.abs(cons.evaluate(t)[2]).max())


def test_polar_keyframes_turn_a_rigid_body_without_shortening_it(tmp_path):
    """Two keyframes: the straight beam, and the same beam turned rigidly by 90 degrees about its root.
    Polar interpolation keeps every chord length and gradient norm at all times (a rigid rotation);
    component-wise interpolation shrinks them to cos(45 deg) = 0.707 half-way."""
    plan0 = parse_plan(BASE.replace("PROFILE", "paper_quadratic"))
    mesh = build_mesh(plan0)
    e0 = mesh.reference.reshape(-1, 3, 2)
    turn = np.array([[0.0, 1.0], [-1.0, 0.0]])  # -90 degrees (bending down)
    e1 = e0 @ turn.T
    q = np.stack([e0.ravel(), e1.ravel()])
    shapes = {"times_s": [0.0, 0.01], "q": q.tolist(), "n_elements": 8, "length_m": 0.5, "height_m": 0.2}
    (tmp_path / "shapes.json").write_text(json.dumps(shapes))
    t = np.linspace(0.0, 0.01, 11)
    lengths = {}
    for interpolation in ("polar", "cartesian"):
        text = BASE.replace("quarter_circle: {radius_m: 0.25, gradients: follow}",
                            f"keyframes: {{shapes: shapes.json, interpolation: {interpolation}}}")
        plan = parse_plan(text.replace("PROFILE", "paper_quadratic") + "constraints: positions_and_gradients\n",
                          tmp_path / "plan.yaml")
        cons = build_constraints(plan, mesh)
        full = np.repeat(mesh.reference[None], len(t), 0)
        full[:, cons.dofs] = cons.evaluate(t)[0]
        e = full.reshape(len(t), -1, 3, 2)
        lengths[interpolation] = (np.linalg.norm(np.diff(e[:, :, 0], axis=1), axis=-1) / (0.5 / 8),
                                  np.linalg.norm(e[:, :, 1:], axis=-1))
    for ratio in lengths["polar"]:
        np.testing.assert_allclose(ratio, 1.0, atol=1e-12)
    assert lengths["cartesian"][1][5].min() == pytest.approx(np.sqrt(0.5), abs=1e-9)


@pytest.mark.parametrize("content", ["[1, 2]", '{"frames": [1, 2], "n_elements": 1, "length_m": 1, "height_m": 1}'])
def test_a_shapes_file_that_is_not_an_object_is_a_named_error(tmp_path, content):
    from msc.pipeline.trajectory import load_nodal_frames

    path = tmp_path / "shapes.json"
    path.write_text(content)
    with pytest.raises(ValueError, match="shapes.json is not a shapes file"):
        load_nodal_frames(path)
