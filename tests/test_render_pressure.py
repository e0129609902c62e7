"""The pressure-driven photo sets (sample_images/pneunet_dynamic, pneunet_two_groups, pneunet_static),
rendered by ``python sample_images/render.py pressure`` from msc's own forward model under known chamber
pressures: their files agree with each other and the stored states are what they claim to be. Nothing
is re-rendered; the model is rebuilt from what pressure_truth.json records (body, material, gravity,
chambers, simulation mesh), so the records alone reproduce the states."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
import yaml

from msc.pipeline.ancf import Material, Mesh, build_model, clamped_dofs, elastic_forces, position_at
from msc.pipeline.integrate import Loads, integrate, solve_static
from msc.pipeline.pressure import build_layout

SAMPLES = Path(__file__).resolve().parents[1] / "sample_images"
SETS = ("pneunet_dynamic", "pneunet_two_groups", "pneunet_static", "pneunet_ramp", "pneunet_calibration",
        "pneunet_two_kinks")


def load(name: str) -> SimpleNamespace:
    folder = SAMPLES / name
    with open(folder / "frames.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    read = lambda file: json.loads((folder / file).read_text())  # noqa: E731
    return SimpleNamespace(folder=folder, rows=rows, shapes=read("ground_truth.json"),
                           truth=read("pressure_truth.json"), camera=read("camera.json"),
                           plan=yaml.safe_load((folder / "plan.yaml").read_text()))


def simulation_model(truth: dict):
    """(mesh, model, layout) of the simulation as pressure_truth.json records it."""
    sim = truth["simulation_mesh"]
    mesh = Mesh.straight(sim["n_elements"], sim["length_m"], sim["height_m"], sim["width_m"])
    model = build_model(mesh, Material(**truth["material"]), truth["gravity_m_s2"])
    section = SimpleNamespace(mode=truth["mode"], points=[],
                              chambers=[SimpleNamespace(polygon_m=None, **c) for c in truth["chambers"]])
    return mesh, model, build_layout(mesh, section)


def fine_q(shapes: dict) -> np.ndarray:
    return np.array([np.ravel(f["nodes"]) for f in shapes["fine_mesh"]["frames"]])


def tip_rotation_deg(q: np.ndarray) -> float:
    tip = q.reshape(-1, 6)[-1]
    return float(np.degrees(np.arctan2(-tip[3], tip[2])))


@pytest.fixture(scope="module", params=SETS)
def photo_set(request):
    return load(request.param)


def test_files_agree_on_frames_times_and_pressures(photo_set):
    s = photo_set
    times = [float(r["time"]) for r in s.rows]
    assert [r["image"] for r in s.rows] == [f["image"] for f in s.truth["frames"]]
    for frames in (s.shapes["frames"], s.shapes["fine_mesh"]["frames"], s.truth["frames"]):
        np.testing.assert_allclose([f["time_s"] for f in frames], times, rtol=0, atol=1e-12)
    w, h = s.camera["image_size_px"]
    for row, frame in zip(s.rows, s.truth["frames"]):
        img = cv2.imread(str(s.folder / row["image"]))
        assert img.shape == (h, w, 3)
        u0, v0, u1, v1 = frame["bounding_box_px"]
        assert 0 <= u0 and 0 <= v0 and u1 < w and v1 < h  # the whole body is in the picture
    assert len(s.truth["channels"]) == len({c["line"] for c in s.truth["chambers"]})
    assert s.shapes["mesh"]["n_elements"] == 8  # the coarse ground truth; the plans fit with the simulation's 16
    assert s.shapes["fine_mesh"]["n_elements"] == s.truth["simulation_mesh"]["n_elements"] == s.plan["body"]["elements"] == 16
    chambers = [{k: c[k] for k in ("x1_start_m", "x1_end_m", "offset_m", "height_m")} for c in s.truth["chambers"]]
    assert [{k: c[k] for k in chambers[0]} for c in s.plan["pressure"]["chambers"]] == chambers
    assert s.plan["pressure"]["mode"] == s.truth["mode"]
    assert "duration_s" not in s.plan["motion"]
    if s.truth["mode"] == "per_line":
        assert [c["line"] for c in s.plan["pressure"]["chambers"]] == [c["line"] for c in s.truth["chambers"]]
    if "pressure_pa" in s.rows[0]:
        np.testing.assert_allclose([float(r["pressure_pa"]) for r in s.rows],
                                   [f["pressures_pa"][0] for f in s.truth["frames"]], rtol=1e-6)
    if "dense" in s.truth:  # the photos' pressures are the dense table's at the photo times
        dense = s.truth["dense"]
        for frame in s.truth["frames"]:
            k = int(round(frame["time_s"] / dense["interval_s"]))
            assert dense["times_s"][k] == pytest.approx(frame["time_s"], abs=1e-12)
            got = [dense["pressures_pa"][name][k] for name in s.truth["channels"]]
            np.testing.assert_allclose(got, frame["pressures_pa"], rtol=0, atol=1e-5)


def test_eight_element_truth_is_the_sixteen_element_field_at_its_nodes(photo_set):
    """Node k of the 8-element truth sits at x1 = k L/8, node 2k of the simulation mesh: the same
    position (also through the field, position_at), r_x and r_y."""
    s = photo_set
    mesh, _, _ = simulation_model(s.truth)
    x1 = np.linspace(0, mesh.length_m, 9)
    for coarse, q in zip(s.shapes["frames"], fine_q(s.shapes)):
        nodes = np.array(coarse["nodes"])
        np.testing.assert_allclose(nodes, q.reshape(-1, 6)[::2], rtol=0, atol=1e-11)
        np.testing.assert_allclose(nodes[:, :2], position_at(mesh, q, x1, np.zeros(9)), rtol=0, atol=1e-11)


def test_stored_tip_rotations_and_the_range_reached(photo_set):
    s = photo_set
    rotations = [tip_rotation_deg(q) for q in fine_q(s.shapes)]
    np.testing.assert_allclose(rotations, [f["tip_rotation_deg"] for f in s.truth["frames"]], atol=1e-3)
    soft = s.folder.name == "pneunet_calibration"  # E = 0.8 MPa: 1.5 x the sag of the others
    assert (8.0 < rotations[0] < 11.0) if soft else (5.0 < rotations[0] < 8.0)  # the rest photo sags (6.3 deg)
    if s.folder.name == "pneunet_two_kinks":  # the base line falls back to 150 kPa: 46 deg at the end
        assert 40.0 < rotations[-1] < 60.0
    elif s.folder.name != "pneunet_two_groups":
        assert 60.0 < rotations[-1] < 120.0


@pytest.mark.parametrize("name", ["pneunet_dynamic", "pneunet_two_groups", "pneunet_two_kinks"])
def test_photo_zero_is_the_static_sag_at_zero_pressure(name):
    s = load(name)
    mesh, model, _ = simulation_model(s.truth)
    rest = solve_static(model, clamped_dofs(0)).q
    q0 = fine_q(s.shapes)[0]
    assert np.abs(q0 - rest).max() < 1e-9
    assert all(p == 0.0 for p in s.truth["frames"][0]["pressures_pa"])
    assert -rest[-5] > 0.009  # 9.4 mm of tip sag: the rest photo is not straight


@pytest.mark.parametrize("name", ["pneunet_dynamic", "pneunet_two_groups"])
def test_the_recorded_pressure_drives_the_body_through_the_photos(name):
    """Integrating from photo 0 under the 1 ms pressure table of pressure_truth.json (the render used the
    functions sampled every 0.1 ms) reproduces every photographed state to 2e-5 m (measured 5e-6 m;
    one pixel is 2.9e-4 m): the photos are the forward model's response to the recorded pressure."""
    s = load(name)
    mesh, model, layout = simulation_model(s.truth)
    dense, qs = s.truth["dense"], fine_q(s.shapes)
    times = [f["time_s"] for f in s.truth["frames"]]
    table = np.stack([dense["pressures_pa"][c] for c in s.truth["channels"]], 1)
    loads = Loads(pressure_times_s=dense["times_s"], pressures_pa=table, chamber_blocks=layout.element_blocks)
    sol = integrate(model, qs[0], np.zeros(mesh.n_dof), times[-1], s.truth["simulation"]["time_step_s"],
                    clamped_dofs(0), loads=loads, output_times=times)
    positions = lambda q: q.reshape(len(times), -1, 6)[:, :, :2]  # noqa: E731
    assert np.abs(positions(sol.q) - positions(qs)).max() < 2e-5
    assert np.abs(positions(qs)[-1] - positions(qs)[0]).max() > 0.05  # and the body moved


@pytest.mark.parametrize("name", ["pneunet_static", "pneunet_calibration"])
def test_static_frames_are_equilibria_at_their_pressures(name):
    """Q_k(q) + Q_g + p K q = 0 on the free dofs for every stored state (measured 1e-12 N), and a
    pressure 1 % off leaves a residual far above that (the calibration set at its own E, 0.8 MPa)."""
    s = load(name)
    mesh, model, layout = simulation_model(s.truth)
    free = np.arange(6, mesh.n_dof)
    scale = np.abs(model.gravity_force).max()

    def residual(q, p):
        return np.abs((elastic_forces(model, q) + model.gravity_force + p * (layout.matrices[0] @ q))[free]).max()

    for frame, q in zip(s.truth["frames"], fine_q(s.shapes)):
        p = frame["pressures_pa"][0]
        assert residual(q, p) < 1e-8 * scale
        if p > 0:
            assert residual(q, 1.01 * p) > 1e-3 * scale


def test_the_calibration_table_is_the_photographed_bend_with_protractor_noise():
    """bending.csv: the tip rotation of every photographed state against the rest photo, within 4 x the
    stated 0.5 deg scatter (and not equal to it: the noise is there)."""
    s = load("pneunet_calibration")
    rows = [r for r in (s.folder / "bending.csv").read_text().splitlines() if r and not r.startswith("#")][1:]
    table = np.array([[float(v) for v in r.split(",")] for r in rows])
    rotations = np.array([tip_rotation_deg(q) for q in fine_q(s.shapes)])
    np.testing.assert_allclose(table[:, 0], [f["pressures_pa"][0] for f in s.truth["frames"]])
    residual = table[:, 1] - (rotations - rotations[0])
    assert np.abs(residual).max() < 2.0 and np.abs(residual).max() > 0.05
    assert s.truth["material"]["youngs_modulus_pa"] == 8e5 and float(s.plan["body"]["material"]["youngs_modulus_pa"]) == 1.2e6
