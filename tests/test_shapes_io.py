"""Point-cloud readers (CSV, NPZ, JSON) and the shapes.json writer/reader: round trips and clear errors."""

import json

import numpy as np
import pytest

from msc.pipeline.artifacts import NodalFrames, PointCloud
from msc.pipeline.shapes_io import (InputFileError, read_frame_columns, read_points, read_shapes, write_points_csv,
                                write_points_json, write_shapes)


def sample_cloud(weights=True):
    rng = np.random.default_rng(0)
    n = 50
    frame = np.repeat([0, 1, 2], n)
    material = np.column_stack([rng.uniform(0, 0.5, 3 * n), rng.uniform(-0.1, 0.1, 3 * n)])
    spatial = material + rng.normal(scale=0.01, size=material.shape)
    w = rng.uniform(0.5, 2, 3 * n) if weights else None
    return PointCloud([0.0, 0.002, 0.004], frame, material, spatial, w, "x")


def assert_same_cloud(a, b):
    np.testing.assert_array_equal(a.times_s, b.times_s)
    np.testing.assert_array_equal(a.frame, b.frame)
    np.testing.assert_array_equal(a.material, b.material)
    np.testing.assert_array_equal(a.spatial, b.spatial)
    np.testing.assert_array_equal(a.weights, b.weights)


def test_csv_round_trip(tmp_path):
    cloud = sample_cloud()
    path = write_points_csv(tmp_path / "p.csv", cloud)
    back = read_points(path)
    assert_same_cloud(back.cloud, cloud)
    assert back.cloud.source == str(path) and back.length_m is None


def test_csv_without_weight_and_with_arbitrary_labels(tmp_path):
    path = tmp_path / "p.csv"
    path.write_text("# lab export\nframe,time,x1,x2,X,Y\n7,0.5,0.1,0,0.1,0\n3,0.25,0.2,0.01,0.2,0.01\n7,0.5,0.3,0,0.3,0\n")
    cloud = read_points(path).cloud
    np.testing.assert_array_equal(cloud.times_s, [0.25, 0.5])
    np.testing.assert_array_equal(cloud.frame, [1, 0, 1])
    np.testing.assert_array_equal(cloud.weights, [1, 1, 1])


def test_npz_round_trip_both_time_layouts(tmp_path):
    cloud = sample_cloud()
    arrays = dict(frame=cloud.frame, x1=cloud.material[:, 0], x2=cloud.material[:, 1], X=cloud.spatial[:, 0],
                  Y=cloud.spatial[:, 1], weight=cloud.weights)
    np.savez(tmp_path / "a.npz", time=cloud.times_s[cloud.frame], **arrays)
    np.savez(tmp_path / "b.npz", times_s=cloud.times_s, length_m=0.5, height_m=0.2, **arrays)
    assert_same_cloud(read_points(tmp_path / "a.npz").cloud, cloud)
    b = read_points(tmp_path / "b.npz")
    assert_same_cloud(b.cloud, cloud)
    assert (b.length_m, b.height_m, b.width_m) == (0.5, 0.2, None)


def test_json_round_trip(tmp_path):
    cloud = sample_cloud()
    path = write_points_json(tmp_path / "p.json", cloud, 0.5, 0.2, 0.015, images=["a.png", "b.png", "c.png"])
    doc = json.loads(path.read_text())
    assert doc["schema"] == "msc.pointcloud/1" and doc["frames"][1]["image"] == "b.png"
    back = read_points(path)
    assert_same_cloud(back.cloud, cloud)
    assert (back.length_m, back.height_m, back.width_m) == (0.5, 0.2, 0.015)
    no_w = write_points_json(tmp_path / "q.json", sample_cloud(weights=False), 0.5, 0.2)
    assert "weight" not in json.loads(no_w.read_text())["frames"][0]
    assert read_points(no_w).width_m is None


def test_shapes_round_trip_and_schema(tmp_path):
    rng = np.random.default_rng(1)
    frames = NodalFrames([0.0, 0.01], rng.normal(size=(2, 54)), 8, 0.5, 0.2, None, [1e-5, 2e-5], [3e-5, 4e-5],
                         "least_squares")
    path = write_shapes(tmp_path / "out" / "shapes.json", frames, source="p.csv")
    doc = json.loads(path.read_text())
    assert doc["schema"] == "msc.shapes/1"
    assert doc["coordinate_order"] == ["x", "y", "r_x1", "r_x2", "r_y1", "r_y2"]
    assert doc["mesh"] == {"n_elements": 8, "length_m": 0.5, "height_m": 0.2, "width_m": None}
    assert doc["frames"][1]["nodes"][8] == frames.q[1, 48:54].tolist()  # node 9, Table 2 order
    back = read_shapes(path)
    np.testing.assert_array_equal(back.q, frames.q)
    np.testing.assert_array_equal(back.times_s, frames.times_s)
    np.testing.assert_array_equal(back.rms_residual_m, frames.rms_residual_m)
    assert back.method == "least_squares" and back.width_m is None and back.n_elements == 8
    assert [p.name for p in path.parent.iterdir()] == ["shapes.json"]  # no temporary file left
    assert "gravity_direction" not in doc and back.gravity_direction is None  # unknown: none written, None read


def test_gravity_direction_round_trip(tmp_path):
    """Down in the shapes' frame (from photos) is a top-level "gravity_direction": [gx, gy], read back as
    NodalFrames.gravity_direction (unit length); a file without it reads as None."""
    down = np.array([np.sin(np.radians(4.8)), -np.cos(np.radians(4.8))])
    frames = NodalFrames([0.0], np.zeros((1, 12)), 1, 0.5, 0.2, gravity_direction=2.0 * down)
    path = write_shapes(tmp_path / "s.json", frames)
    doc = json.loads(path.read_text())
    np.testing.assert_allclose(doc["gravity_direction"], down)
    np.testing.assert_allclose(read_shapes(path).gravity_direction, down)


@pytest.mark.parametrize("name, text, words", [
    ("h.csv", "frame,t,x1,x2,X,Y\n0,0,0,0,0,0\n", ["line 1", "header", "frame,time,x1,x2,X,Y"]),
    ("v.csv", "frame,time,x1,x2,X,Y\n0,0,0,0,0,0\n0,0,0.1,abc,0,0\n", ["line 3", "x2", "'abc'", "not a number"]),
    ("c.csv", "frame,time,x1,x2,X,Y\n0,0,0,0,0\n", ["line 2", "5 values, expected 6"]),
    ("n.csv", "frame,time,x1,x2,X,Y\n0,0,0,0,nan,0\n", ["line 2", "X", "finite"]),
    ("t.csv", "frame,time,x1,x2,X,Y\n0,0,0,0,0,0\n0,0.1,0,0,0,0\n", ["line 3", "same time"]),
    ("e.csv", "frame,time,x1,x2,X,Y\n", ["no points"]),
    ("w.csv", "frame,time,x1,x2,X,Y,weight\n0,0,0,0,0,0,-1\n", ["line 2", "negative"]),
    ("s.json", '{"schema": "other"}', ["schema", "msc.pointcloud/1"]),
    ("b.json", '{"schema": ', ["not valid JSON", "line 1"]),
    ("f.json", '{"schema": "msc.pointcloud/1", "length_m": 0.5, "height_m": 0.2, "frames": [{"time_s": 0, "x1": [0], '
               '"x2": [0, 1], "X": [0], "Y": [0]}]}', ["frames[0].x2", "has 2 values", "one value per point"]),
    ("l.json", '{"schema": "msc.pointcloud/1", "height_m": 0.2, "frames": [{"time_s": 0, "x1": [0], "x2": [0], '
               '"X": [0], "Y": [0]}]}', ["length_m", "missing"]),
    ("p.txt", "x", ["unknown point-file type", ".csv"]),
])
def test_bad_point_files_name_the_file_and_the_place(tmp_path, name, text, words):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(InputFileError) as info:
        read_points(path)
    message = str(info.value)
    assert message.startswith(str(path))
    for word in words:
        assert word in message, message


def test_bad_npz_and_missing_files(tmp_path):
    np.savez(tmp_path / "m.npz", frame=[0], x1=[0.0], x2=[0.0], X=[0.0])
    with pytest.raises(InputFileError, match="missing array.*Y.*time or times_s"):
        read_points(tmp_path / "m.npz")
    (tmp_path / "z.npz").write_text("not a zip")
    with pytest.raises(InputFileError, match="not a readable .npz"):
        read_points(tmp_path / "z.npz")
    with pytest.raises(InputFileError, match="no such file"):
        read_points(tmp_path / "none.csv")


@pytest.mark.parametrize("mutate, words", [
    (lambda d: d.update(schema="msc.pointcloud/1"), ["schema", "msc.shapes/1"]),
    (lambda d: d["mesh"].update(n_elements=0), ["mesh.n_elements"]),
    (lambda d: d["frames"][0].update(nodes=[[0] * 6] * 3), ["frames[0].nodes", "9 lists of 6"]),
    (lambda d: d["frames"][1].update(time_s=-1), ["frames[1].time_s", "increase"]),
    (lambda d: d["mesh"].pop("height_m"), ["mesh.height_m", "missing"]),
    (lambda d: d.update(gravity_direction=[0, 0]), ["gravity_direction", "not both zero"]),
    (lambda d: d.update(gravity_direction=[0, "down"]), ["gravity_direction", "two finite numbers"]),
    (lambda d: d.update(gravity_direction=[0, -1, 0]), ["gravity_direction", "[gx, gy]"]),
])
def test_bad_shapes_files(tmp_path, mutate, words):
    frames = NodalFrames([0.0, 0.01], np.zeros((2, 54)), 8, 0.5, 0.2, 0.015, [0, 0], [0, 0], "mass_matrix")
    path = write_shapes(tmp_path / "s.json", frames)
    doc = json.loads(path.read_text())
    mutate(doc)
    path.write_text(json.dumps(doc))
    with pytest.raises(InputFileError) as info:
        read_shapes(path)
    for word in words:
        assert word in str(info.value), str(info.value)
    assert str(info.value).startswith(str(path))


def test_npz_with_non_numeric_or_bad_dimensions_names_the_array(tmp_path):
    base = dict(frame=[0] * 6, x1=np.linspace(0, 0.5, 6), x2=np.zeros(6), X=np.linspace(0, 0.5, 6), Y=np.zeros(6))
    cases = [
        (dict(times_s=np.array(["a"])), "times_s"),
        (dict(time=np.zeros(6), length_m=np.array([])), "length_m"),
        (dict(time=np.zeros(6), height_m="0.2"), "height_m"),
        (dict(time=np.zeros(6), length_m=-0.5), "length_m"),
    ]
    for k, (extra, word) in enumerate(cases):
        path = tmp_path / f"bad{k}.npz"
        np.savez(path, **base, **extra)
        with pytest.raises(InputFileError) as info:
            read_points(path)
        assert str(info.value).startswith(str(path)) and word in str(info.value)


def test_shapes_file_with_a_non_string_method_names_the_field(tmp_path):
    import json

    from msc.pipeline.artifacts import NodalFrames
    from msc.pipeline.shapes_io import write_shapes

    path = write_shapes(tmp_path / "s.json", NodalFrames([0.0], np.zeros((1, 12)), 1, 0.5, 0.2))
    doc = json.loads(path.read_text())
    doc["frames"][0]["method"] = [1]
    path.write_text(json.dumps(doc))
    with pytest.raises(InputFileError, match=r"frames\[0\]\.method"):
        read_shapes(path)


def test_atomic_writes_keep_the_usual_file_mode(tmp_path):
    import os

    from msc.pipeline.shapes_io import atomic_write_text

    mask = os.umask(0o022)
    try:
        path = atomic_write_text(tmp_path / "a.txt", "x")
    finally:
        os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o644  # as open() would give, not mkstemp's 0o600


def test_per_frame_extras_and_warnings_round_trip_and_old_readers_ignore_them(tmp_path):
    """Photos add the image, its coverage and the frames.csv columns per frame, and warnings; read_shapes
    reads such a file as before, read_frame_columns returns the columns (and {} for a file without)."""
    frames = NodalFrames([0.0, 0.5], np.zeros((2, 12)), 1, 0.5, 0.2)
    info = [{"image": "a.png", "coverage": np.float64(0.99), "columns": {"pressure_pa": np.int64(0), "b_pa": 1.5}},
            {"image": "b.png", "coverage": 1.0, "columns": {"pressure_pa": 2000.0, "b_pa": 2.5}}]
    path = write_shapes(tmp_path / "s.json", frames, "imgs", frame_info=info, warnings=["suspicious"])
    doc = json.loads(path.read_text())
    assert doc["warnings"] == ["suspicious"] and doc["frames"][0]["coverage"] == 0.99
    np.testing.assert_array_equal(read_shapes(path).q, frames.q)
    columns = read_frame_columns(path)
    np.testing.assert_array_equal(columns["pressure_pa"], [0.0, 2000.0])
    np.testing.assert_array_equal(columns["b_pa"], [1.5, 2.5])
    plain = write_shapes(tmp_path / "plain.json", frames)
    assert read_frame_columns(plain) == {} and "warnings" not in json.loads(plain.read_text())
    doc["frames"][1]["columns"] = {"pressure_pa": "high", "b_pa": 1.0}
    path.write_text(json.dumps(doc))
    with pytest.raises(InputFileError, match=r"frames\[1\].columns.pressure_pa must be a finite number"):
        read_frame_columns(path)
