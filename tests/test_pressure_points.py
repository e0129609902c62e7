"""fit_to: points (pipeline/pressure/observe.py): the normal distance of measured points to the model's
material lines, its exact Jacobian (finite differences), the pressures of exact static shapes from points
alone, and the points in shapes.json (written by msc reconstruct, read back, refused when missing)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from msc.cli.main import app
from msc.pipeline.ancf import Mesh, position_at
from msc.pipeline.integrate import Loads, integrate, solve_static
from msc.pipeline.pressure.fit import _basis, _knots, dynamic_fit, quasi_static_fit, residual_map
from msc.pipeline.pressure.observe import PointTarget, foot_points
from msc.pipeline.shapes_io import InputFileError, read_frame_points, read_shapes

from test_pressure_fit import L, setup

ROOT = Path(__file__).resolve().parents[1]
runner = CliRunner(env={"COLUMNS": "200"})


def measured_points(mesh, q, n: int = 200, seed: int = 3, slide_m: float = 0.0):
    """Points on the body of q at random (x1, x2), labelled x1 + slide_m * sin(...) (a wrong arc-length
    labelling, which the point residual must not see) -> (X (n, 2), labels x1 (n,), x2 (n,), weights (n,))."""
    rng = np.random.default_rng(seed)
    x1 = rng.uniform(0.0, mesh.length_m, n)
    x2 = rng.uniform(-0.45 * mesh.height_m, 0.45 * mesh.height_m, n)
    X = position_at(mesh, q, x1, x2)
    labels = np.clip(x1 + slide_m * np.sin(np.pi * x1 / mesh.length_m), 0.0, mesh.length_m)
    return X, labels, x2, rng.uniform(0.5, 1.5, n)


def test_point_residual_jacobian_matches_finite_differences():
    """d residual / dq = -w n^T S(x1*, x2) (the foot point's motion drops out): central differences of the
    whole residual, foot points recomputed, agree to 1e-6 relative."""
    mesh, model, layout, fixed = setup("two")
    q0 = solve_static(model, fixed, pressures_pa=np.array([1.5e5, 8e4]), chamber_blocks=layout.element_blocks).q
    X, x1, x2, w = measured_points(mesh, q0, 120)
    rng = np.random.default_rng(7)
    X = X + rng.normal(0.0, 5e-5, X.shape)  # off the body: non-zero distances
    obs = PointTarget(mesh, X, x1, x2, w, q0[-6:-4] + 1e-4)
    q = q0 + rng.normal(0.0, 1e-5, q0.shape)
    J = obs.jacobian(q)
    h = 1e-7
    fd = np.stack([(obs.residual(q + h * e) - obs.residual(q - h * e)) / (2 * h) for e in np.eye(len(q))], 1)
    assert J.shape == fd.shape == (len(X) + 2, mesh.n_dof)
    assert np.abs(J - fd).max() <= 1e-6 * np.abs(fd).max()


def test_foot_points_are_the_closest_points_of_the_material_line():
    mesh, model, layout, fixed = setup("two")
    q = solve_static(model, fixed, pressures_pa=np.array([2e5, 1e5]), chamber_blocks=layout.element_blocks).q
    X, x1, x2, _ = measured_points(mesh, q, 50, slide_m=0.002)
    found = foot_points(mesh, q, X, x1, x2)
    exact = measured_points(mesh, q, 50)[1]
    assert np.abs(found - exact).max() < 1e-9


def test_pressures_of_exact_shapes_from_wrongly_labelled_points():
    """Points of static equilibria of two chamber groups, labelled along the body up to 2 mm wrong (a
    labelling that the positions fit would read as a shape): fit_to points gives the pressures back to
    1e-6 relative, with a ~zero misfit."""
    mesh, model, layout, fixed = setup("two")
    truth = np.array([[0.0, 0.0], [1.2e5, 9e4], [2.5e5, 1.5e5]])
    targets = np.array([solve_static(model, fixed, pressures_pa=p, chamber_blocks=layout.element_blocks).q for p in truth])
    obs = []
    for q in targets:
        X, x1, x2, w = measured_points(mesh, q, 200, slide_m=0.002)
        obs.append(PointTarget(mesh, X, x1, x2, w, q[-6:-4]))
    at_rest = np.repeat(mesh.reference[None], len(targets), axis=0)  # the nodes say nothing: the points must
    fits = quasi_static_fit(model, fixed, layout, at_rest, np.arange(3.0), residual_map(mesh, fixed), 0.0, 5e5,
                            observations=obs)
    got = np.array([f.pressures_pa for f in fits])
    assert np.abs(got - truth).max() <= 1e-6 * np.abs(truth).max()
    assert all(f.reachable and f.rms_m < 1e-9 for f in fits)


@pytest.fixture(scope="module")
def reconstructed(tmp_path_factory):
    folder = tmp_path_factory.mktemp("points")
    r = runner.invoke(app, ["reconstruct", str(ROOT / "sample_images" / "pneunet_static"), "--length", "0.112",
                            "--elements", "8", "--out", str(folder / "shapes.json"), "--no-log", "-q"])
    assert r.exit_code == 0, r.output
    return folder / "shapes.json"


def test_reconstruct_writes_a_sample_of_the_measured_points(reconstructed):
    """At most 24 points per element and frame, inside the straight body of the reconstruction's height
    (the labels x2 are the photo's: normal offset over the local thickness times that height)."""
    points = read_frame_points(reconstructed)
    height = json.loads(reconstructed.read_text())["mesh"]["height_m"]
    assert points is not None and len(points) == 8
    for table in points:
        assert 8 <= len(table) <= 24 * 8 and np.all(table[:, 4] > 0)
        assert np.all((table[:, 0] >= 0) & (table[:, 0] <= L)) and np.all(np.abs(table[:, 1]) <= height / 2 + 1e-9)
    # the points are the frames' own (x, y in m, labelled where they are): on the reconstructed body of
    # their frame to a fraction of a millimetre, and off the body of another frame
    frames = read_shapes(reconstructed)
    mesh = Mesh.straight(frames.q.shape[1] // 6 - 1, L, height, 0.02)
    def misfit(k, q):
        table = points[k]
        return PointTarget(mesh, table[:, 2:4], table[:, 0], table[:, 1], table[:, 4], q[-6:-4]).misfit(q)
    for k, q in enumerate(frames.q):
        rms, worst = misfit(k, q)
        assert rms < 2e-4 and worst < 1e-3, (k, rms, worst)
    assert misfit(len(points) - 1, frames.q[0])[0] > 10 * misfit(len(points) - 1, frames.q[-1])[0]


def test_bad_points_are_named(reconstructed, tmp_path):
    doc = json.loads(reconstructed.read_text())
    doc["frames"][2]["points"]["weight"][0] = -1.0
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(InputFileError, match=r"frames\[2\]\.points\.weight must be positive"):
        read_frame_points(bad)
    del doc["frames"][1]["points"]
    bad.write_text(json.dumps(doc))
    with pytest.raises(InputFileError, match=r"frames\[1\]\.points is missing"):
        read_frame_points(bad)


def test_fit_to_points_without_points_is_one_line_and_exit_1(reconstructed, tmp_path):
    doc = json.loads(reconstructed.read_text())
    for frame in doc["frames"]:
        del frame["points"]
    (tmp_path / "shapes.json").write_text(json.dumps(doc))
    plan = (ROOT / "sample_images" / "pneunet_static" / "plan.yaml").read_text()
    plan = plan.replace("elements: 16", "elements: 8").replace("fit: {dynamic: false}", "fit: {dynamic: false, fit_to: points}")
    assert "fit_to: points" in plan
    (tmp_path / "plan.yaml").write_text(plan)
    r = runner.invoke(app, ["control", str(tmp_path / "plan.yaml"), "--out", str(tmp_path / "run"), "--no-log", "-q"])
    assert r.exit_code == 1, r.output
    lines = [line for line in r.output.splitlines() if line.strip()]
    assert len(lines) == 1 and "fit_to: points needs the measured points" in lines[0] and "Traceback" not in r.output


def test_default_fit_to_falls_back_to_positions_without_points(reconstructed, tmp_path):
    """fit_to unset: points when every keyframe carries them, else positions (no error), and the summary
    and the printed table say which."""
    plan = (ROOT / "sample_images" / "pneunet_static" / "plan.yaml").read_text().replace("elements: 16", "elements: 8")
    assert "fit_to" not in plan
    doc = json.loads(reconstructed.read_text())
    for with_points in (True, False):
        folder = tmp_path / str(with_points)
        folder.mkdir()
        if not with_points:
            del doc["frames"][1]["points"]
        (folder / "shapes.json").write_text(json.dumps(doc))
        (folder / "plan.yaml").write_text(plan)
        r = runner.invoke(app, ["control", str(folder / "plan.yaml"), "--out", str(folder / "run"), "--no-log"])
        assert r.exit_code == 0, r.output
        expected = "points" if with_points else "positions"
        summary = json.loads((folder / "run" / "summary.json").read_text())
        assert summary["pressure_fit"]["fit_to"] == expected
        assert any(line.split()[:4] == ["pressure", "fit", "to", expected] for line in r.output.splitlines()), r.output


def test_point_rows_correlated_along_the_body_widen_the_covariance():
    """fit_to: points' covariance counts a photo's rows as n_k / tau_k independent ones (fit._schedule_covariance):
    white residuals give tau = 1 and the classical term back; residuals correlated along the body (AR(1),
    rho = 0.9, as smooth as an extraction's error) give tau near (1 + rho) / (1 - rho) = 19, so the classical
    term grows by tau and the whole (classical + per-photo sandwich, which on average already holds one tau,
    but noisily with six photos) grows 1.3-4x. The leverage adjustment of the per-photo sandwich (CR3) widens it."""
    from msc.pipeline.pressure.fit import _autocorrelation_time, _correlation_length, _schedule_covariance

    rng = np.random.default_rng(3)
    n, n_th, photos = 400, 3, 6
    # smooth along each photo's rows, as a shape sensitivity is
    J = np.vstack([np.cumsum(rng.normal(size=(n, n_th)), axis=0) / np.sqrt(n) for _ in range(photos)])
    white = rng.normal(size=(photos, n))
    assert _autocorrelation_time(white[0], _correlation_length(list(white))) < 1.3
    ar = np.zeros((photos, n))
    for k in range(photos):
        for i in range(1, n):
            ar[k, i] = 0.9 * ar[k, i - 1] + rng.normal()
    m = _correlation_length(list(ar))
    assert 8 <= m <= n // 4
    assert 8 < np.mean([_autocorrelation_time(e, m) for e in ar]) < 25
    with_leverage = [_schedule_covariance(J, r.ravel(), [n] * photos, along_body=True) for r in (white, ar)]
    for r, lo, hi in ((white.ravel(), 0.9, 1.3), (ar.ravel(), 1.25, 5.0)):
        plain = _schedule_covariance(J, r, [n] * photos)
        along = _schedule_covariance(J, r, [n] * photos, along_body=True, leverage_adjusted=False)
        ratio = np.diag(along) / np.diag(plain)
        assert np.all(ratio > lo) and np.all(ratio < hi), ratio
    for r, adjusted in zip((white, ar), with_leverage):
        along = _schedule_covariance(J, r.ravel(), [n] * photos, along_body=True, leverage_adjusted=False)
        ratio = np.diag(adjusted) / np.diag(along)
        assert np.all(ratio >= 1.0), ratio


def test_dynamic_fit_recovers_a_schedule_from_wrongly_labelled_points():
    """The dynamic fit observing points (observations=PointTarget) instead of nodes: a pressure history on
    the fit's own knots drives the model from rest; from points on the simulated keyframe shapes, labelled
    along the body up to 2 mm wrong, and no smoothness penalty, the fit gives back the pressure at every
    keyframe to 1e-5 of the peak."""
    mesh, model, layout, fixed = setup()
    key_t = np.array([0.0, 0.025, 0.05, 0.075, 0.1])
    knots = _knots(key_t, 2)
    coeff = 2.5e5 * np.sin(np.linspace(0, 0.9 * np.pi, len(knots) - 4)) ** 2  # p(0) = 0 at rest
    dt = 5e-4  # the fit's own step: the same discretization
    grid = np.arange(201) * dt
    q_rest = solve_static(model, fixed).q
    sim = integrate(model, q_rest, np.zeros(mesh.n_dof), 0.1, dt, fixed,
                    loads=Loads(pressure_times_s=grid, pressures_pa=(_basis(knots, grid) @ coeff)[:, None],
                                chamber_blocks=layout.element_blocks), output_times=key_t, tol=1e-12)
    obs = []
    for k, q in enumerate(sim.q):
        X, x1, x2, w = measured_points(mesh, q, 150, seed=k, slide_m=0.002)
        obs.append(PointTarget(mesh, X, x1, x2, w, q[-6:-4]))
    W = residual_map(mesh, fixed)
    at_rest = np.repeat(q_rest[None], len(key_t), axis=0)  # the nodes say nothing: the points must
    static = quasi_static_fit(model, fixed, layout, at_rest, key_t, W, 0.0, 5e5, observations=obs)
    sched = dynamic_fit(model, fixed, layout, key_t, at_rest, W, static, dt, 0.0, 5e5, knots_per_interval=2,
                        smoothness=0.0, max_iterations=60, observations=obs)
    truth = _basis(knots, key_t) @ coeff
    np.testing.assert_allclose(sched.pressures(key_t)[:, 0], truth, rtol=0, atol=1e-5 * coeff.max())


def test_leverage_adjustment_is_the_cr3_residual():
    """With leverage_adjusted, each photo's sandwich term uses (I - H_kk)^-1 r_k, H_kk = J_k A^-1 J_k^T
    (leverages below the cap here): the covariance differs from the unadjusted one by exactly the
    sandwich of those residuals minus the sandwich of the plain ones, computed here directly."""
    from msc.pipeline.pressure.fit import LEVERAGE_FLOOR, _schedule_covariance

    rng = np.random.default_rng(11)
    n, n_th, photos = 30, 3, 4
    J = np.vstack([rng.normal(size=(n, n_th)) for _ in range(photos)] + [0.1 * rng.normal(size=(2, n_th))])
    r = np.r_[rng.normal(size=n * photos), np.zeros(2)]
    A_inv = np.linalg.inv(J.T @ J)
    plain, adjusted = np.zeros((n_th, n_th)), np.zeros((n_th, n_th))
    for k in range(photos):
        Jk, rk = J[k * n:(k + 1) * n], r[k * n:(k + 1) * n]
        H = Jk @ A_inv @ Jk.T
        assert np.linalg.eigvalsh(H).max() < 1.0 - LEVERAGE_FLOOR  # no cap in play
        g, g_adj = Jk.T @ rk, Jk.T @ np.linalg.solve(np.eye(n) - H, rk)
        plain += np.outer(g, g)
        adjusted += np.outer(g_adj, g_adj)
    expected = A_inv @ (adjusted - plain) @ A_inv * photos / (photos - 1)
    with_cr3 = _schedule_covariance(J, r, [n] * photos, along_body=True)
    without = _schedule_covariance(J, r, [n] * photos, along_body=True, leverage_adjusted=False)
    np.testing.assert_allclose(with_cr3 - without, expected, rtol=1e-9, atol=1e-12 * np.abs(expected).max())
    assert np.abs(expected).max() > 1e-3 * np.abs(without).max()  # the adjustment is not negligible here
