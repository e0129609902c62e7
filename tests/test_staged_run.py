"""Transactional run folders (pipeline.atomic.StagedRun): a run's outputs reach its folder only when it
succeeds; a failing, interrupted or killed run leaves an earlier good run untouched."""

from __future__ import annotations

import json

from msc.pipeline.atomic import MANIFEST, StagedRun


def _run(out, files: dict, folders: dict | None = None):
    staged = StagedRun(out)
    for name, text in files.items():
        (staged.path / name).write_text(text)
    for name, inner in (folders or {}).items():
        (staged.path / name).mkdir()
        for k, text in inner.items():
            (staged.path / name / k).write_text(text)
    return staged


def test_commit_replaces_the_outputs_and_removes_the_stale_ones_of_the_last_run(tmp_path):
    out = tmp_path / "run"
    _run(out, {"summary.json": "1", "a.png": "old figure", "pressure.csv": "1"}, {"overlays": {"f0.png": "1"}}).commit()
    (out / "plan.yaml").write_text("the user's plan")  # not an output: never touched
    names = _run(out, {"summary.json": "2", "pressure.csv": "2"}, {"overlays": {"f1.png": "2"}}).commit()
    assert names == ["overlays", "pressure.csv", "summary.json"]
    assert (out / "summary.json").read_text() == "2" and not (out / "a.png").exists()
    assert sorted(p.name for p in (out / "overlays").iterdir()) == ["f1.png"]
    assert (out / "plan.yaml").read_text() == "the user's plan"
    assert json.loads((out / MANIFEST).read_text())["outputs"] == names
    assert not list(out.glob(".staging-*"))


def test_abandon_keeps_the_earlier_run_and_files_the_logs_if_asked(tmp_path):
    out = tmp_path / "run"
    _run(out, {"summary.json": "good", "run.mcap": "good log"}).commit()
    failed = _run(out, {"run.mcap": "failed log", "pressure.csv": "half"})
    kept = failed.abandon(keep=True)
    assert kept.name.startswith("failed-") and (kept / "run.mcap").read_text() == "failed log"
    assert (out / "summary.json").read_text() == "good" and (out / "run.mcap").read_text() == "good log"
    assert not (out / "pressure.csv").exists()
    bad_input = _run(out, {"run.mcap": "x"})
    assert bad_input.abandon(keep=False) is None
    assert sorted(p.name for p in out.iterdir()) == sorted([MANIFEST, "summary.json", "run.mcap", kept.name])


def test_a_folder_made_for_a_run_that_failed_on_its_input_is_removed(tmp_path):
    out = tmp_path / "new" / "run"
    _run(out, {"run.mcap": "x"}).abandon(keep=False)
    assert not out.exists()


def test_the_staging_folder_of_a_killed_run_is_filed_as_failed(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    dead = out / ".staging-999999999-abcdef"  # no such process
    dead.mkdir()
    (dead / "run.mcap").write_text("killed")
    later = StagedRun(out)
    (recovered,) = later.recovered
    assert recovered.name.endswith("killed-999999999") and (recovered / "run.mcap").read_text() == "killed"
    later.abandon()
