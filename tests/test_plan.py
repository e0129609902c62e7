"""plan.yaml validation: the paper's examples load; errors name the file, the field and the line."""

from pathlib import Path

import numpy as np
import pytest

from msc.pipeline.plan import PlanError, load_plan, parse_plan
from msc.pipeline.trajectory import build_constraints, build_mesh, support_dofs_of

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "paper"

MINIMAL = """\
body:
  length_m: 0.5
  height_m: 0.2
  width_m: 0.015
motion:
  duration_s: 0.01
  quarter_circle: {radius_m: 0.25}
"""


@pytest.mark.parametrize("k, n_constraints", [(1, 16), (2, 48), (3, 48), (4, 48)])
def test_paper_examples_load_with_the_papers_constraint_counts(k, n_constraints):
    plan = load_plan(EXAMPLES / f"example{k}.yaml")
    mesh = build_mesh(plan)
    cons = build_constraints(plan, mesh)
    supports = support_dofs_of(plan)
    assert mesh.n_dof == 54 and len(supports) == 6  # node 1 clamped (Sect. 9.2)
    assert cons.n_constraints == n_constraints  # 16 positions (Example 1), 48 (Examples 2-4)
    assert np.intersect1d(cons.dofs, supports).size == 0


def test_defaults_and_shorthands():
    plan = parse_plan(MINIMAL)
    assert plan.body.elements == 8 and plan.supports.clamped == [1] and plan.output.sample_interval_s == 1e-5
    assert plan.reference_kind == "straight"
    mesh = build_mesh(plan)
    assert build_constraints(plan, mesh).n_constraints == 48  # gradients follow -> positions_and_gradients
    explicit = parse_plan(MINIMAL + "constraints:\n  - {nodes: [2, 3], quantities: [position, r_x]}\n  - {nodes: [9], quantities: [r_y]}\n")
    cons = build_constraints(explicit, build_mesh(explicit))
    assert list(cons.dofs) == [6, 7, 8, 9, 12, 13, 14, 15, 52, 53]
    assert cons.labels[0] == "node2.x" and cons.labels[-1] == "node9.r_y2"
    # supports are excluded even if named
    sup = parse_plan(MINIMAL + "constraints: {nodes: [1, 2], quantities: all_positions}\n")
    assert list(build_constraints(sup, build_mesh(sup)).dofs) == [6, 7]


def _error(text: str, name: str = "plan.yaml") -> str:
    with pytest.raises(PlanError) as exc:
        parse_plan(text, name)
    return str(exc.value)


def test_unknown_field_names_field_and_line():
    msg = _error(MINIMAL.replace("  width_m: 0.015\n", "  width_m: 0.015\n  widht_m: 0.02\n"))
    assert "plan.yaml:5" in msg and "body.widht_m" in msg and "Extra inputs" in msg


def test_wrong_type_names_field_and_line():
    msg = _error(MINIMAL.replace("duration_s: 0.01", "duration_s: ten"))
    assert "plan.yaml:6" in msg and "motion.duration_s" in msg


def test_bad_node_number_names_field_and_line():
    msg = _error(MINIMAL + "constraints:\n  - {nodes: [2, 12], quantities: [position]}\n")
    assert "plan.yaml:9" in msg and "constraints[0].nodes[1]" in msg and "nodes 1..9" in msg
    msg = _error(MINIMAL + "supports: {clamped: [10]}\n")
    assert "supports.clamped[0]" in msg and "plan.yaml:8" in msg


def test_cross_field_rules():
    assert "exactly one of height_m" in _error(MINIMAL.replace("  height_m: 0.2\n", ""))
    msg = _error(MINIMAL.replace("{radius_m: 0.25}", "{gradients: none}") + "constraints: positions_and_gradients\n")
    assert "gradients: none" in msg
    assert "not valid YAML" in _error("body: [1, 2\n")


def test_missing_file_and_pressure_section(tmp_path):
    with pytest.raises(PlanError, match="cannot read plan"):
        load_plan(tmp_path / "nope.yaml")
    plan = parse_plan(MINIMAL + "pressure:\n  mode: shared\n  chambers:\n    - {x1_start_m: 0.05, x1_end_m: 0.45, offset_m: 0.05, height_m: 0.02}\n  max_pa: 5.0e5\n")
    assert plan.pressure.chambers[0].line == "main" and plan.pressure.max_pa == 5e5
    assert "pressure.mode" in _error(MINIMAL + "pressure: {mode: everywhere}\n")


def test_relative_paths_resolve_against_the_plan_folder(tmp_path):
    p = tmp_path / "sub" / "plan.yaml"
    p.parent.mkdir()
    p.write_text(MINIMAL.replace("quarter_circle: {radius_m: 0.25}", "keyframes: {shapes: shapes.json}"))
    plan = load_plan(p)
    assert plan.resolve(plan.motion.keyframes.shapes) == tmp_path / "sub" / "shapes.json"


@pytest.mark.parametrize("old, new, where, message", [
    ("length_m: 0.5", "length_m: .inf", "x.yaml:2: body.length_m", "finite number"),
    ("length_m: 0.5", "length_m: 1e300", "x.yaml:2: body.length_m", "less than or equal to 100 (m)"),
    ("width_m: 0.015", "width_m: 1e-300", "x.yaml:4: body.width_m", "greater than or equal to 0.000001 (m)"),
    ("duration_s: 0.01", "duration_s: .nan", "x.yaml:6: motion.duration_s", "finite number"),
    ("width_m: 0.015", "width_m: 0.015\n  elements: 100000", "x.yaml:5: body.elements", "less than or equal to 1000"),
    ("width_m: 0.015", "width_m: 0.015\n  material: {youngs_modulus_pa: -5}", "body.material.youngs_modulus_pa",
     "greater than or equal to 1"),
    ("width_m: 0.015", "width_m: 0.015\nsupports: {clamped: [1, 2, 3, 4, 5, 6, 7, 8, 9]}", "supports.clamped",
     "every node (1..9) is clamped"),
    ("width_m: 0.015", "width_m: 0.015\nconstraints: {nodes: [1], quantities: all}", "constraints",
     "the constraints prescribe nothing"),
    ("width_m: 0.015\nmotion:\n  duration_s: 0.01", "width_m: 0.015\n  elements: 1000\nmotion:\n  duration_s: 1",
     "output.sample_interval_s", "needs about"),
    ("radius_m: 0.25}", "radius_m: 0.25}\noutput: {sample_interval_s: 1.0e-9}", "output.sample_interval_s",
     "has 1e+07 output samples (at most 1e+06); use output.sample_interval_s of at least 1e-08 s"),
    ("radius_m: 0.25}", "radius_m: 0.25}\npressure: {mode: shared, min_pa: 5.0e5, max_pa: 1.0e5, chambers: "
     "[{x1_start_m: 0.1, x1_end_m: 0.2, offset_m: 0.05, height_m: 0.05}]}", "pressure.min_pa", "is above max_pa"),
])
def test_absurd_and_contradictory_numbers_are_refused_at_the_boundary(old, new, where, message):
    """Infinite, non-finite and out-of-range numbers, a body that cannot move, constraints that prescribe
    nothing, a run too large for memory: one PlanError that names the field (and the line)."""
    assert old in MINIMAL
    with pytest.raises(PlanError) as err:
        parse_plan(MINIMAL.replace(old, new), "x.yaml")
    assert where in str(err.value) and message in str(err.value), str(err.value)


@pytest.mark.parametrize("text, message", [
    ("a: &a [x, x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [{', '.join(['*' + p] * 10)}]\n" for p, c in zip("abcdef", "bcdefg")), "expands to more than"),
    ("a: " + "[" * 5000 + "]" * 5000 + "\n", "nested too deeply"),
    ("a: " + "[" * 60 + "]" * 60 + "\n", "nested more than 40 levels"),
    ("# " + "x" * 1_000_001 + "\n", "characters; a plan is a short YAML file"),
])
def test_yaml_bombs_and_deep_nesting_are_refused_before_they_are_built(text, message):
    with pytest.raises(PlanError, match=message):
        parse_plan(text, "bomb.yaml")
