"""The motion/shape plan (plan.yaml): a typed, validated description of one `msc control` run.

Sections (one per stage, SI units in the field names): ``body``, ``reference``, ``supports``,
``motion``, ``constraints``, ``output``, ``solver`` and the optional ``pressure``. Node numbers are
1-based as in the paper (node 1 is the clamped root). ``load_plan`` reports every problem as one
``PlanError`` whose message names the file, the field path and the YAML line.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, PositiveFloat, PositiveInt, ValidationError, model_validator


class PlanError(ValueError):
    """An invalid plan: the message names the file, the field and the line, and says what to do."""


class _Section(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


# --- body -----------------------------------------------------------------------------------------
class MaterialSpec(_Section):
    """Defaults: the paper's silicone rubber (Sect. 9)."""

    youngs_modulus_pa: PositiveFloat = 1.2e6
    poissons_ratio: float = Field(0.495, gt=-1.0, lt=0.5)
    density_kg_m3: PositiveFloat = 1130.0
    viscosity_pa_s: float = Field(3.0e4, ge=0.0)
    bulk_viscosity_pa_s: float = Field(0.0, ge=0.0)
    law: Literal["plane_stress", "plane_strain"] = "plane_stress"
    poisson_split: bool = True


class TaperSpec(_Section):
    root_height_m: PositiveFloat
    tip_height_m: PositiveFloat


class BodySpec(_Section):
    length_m: PositiveFloat
    height_m: PositiveFloat | None = None
    taper: TaperSpec | None = None
    width_m: PositiveFloat
    elements: PositiveInt = 8
    material: MaterialSpec = MaterialSpec()
    gravity: bool = True

    @model_validator(mode="after")
    def _one_height(self) -> "BodySpec":
        if (self.height_m is None) == (self.taper is None):
            raise ValueError("give exactly one of height_m (constant cross section) or taper {root_height_m, tip_height_m}")
        return self

    @property
    def root_height_m(self) -> float:
        return float(self.height_m if self.taper is None else self.taper.root_height_m)


# --- reference, supports --------------------------------------------------------------------------
class ShapesReference(_Section):
    shapes: str  # a shapes.json, relative to the plan file
    frame: int = Field(0, ge=0)
    # the rest photo shows the body sagging under its own weight (a clamped body photographed with
    # gravity in the photo plane): msc computes the stress-free geometry that sags into the photo.
    # Default: true when body.gravity is on; set false if the photo shows the unloaded body (e.g. it
    # lay on a table, or was photographed before clamping).
    sagged_by_gravity: bool | None = None
    # the stress-free cross-section: the plan's (height_m or taper, default: the photo's thickness
    # reading is noisier than a caliper, and bending stiffness goes as its cube) or the photo's
    thickness: Literal["plan", "photo"] = "plan"


class SupportsSpec(_Section):
    clamped: list[PositiveInt] = [1]
    pinned: list[PositiveInt] = []


# --- motion ---------------------------------------------------------------------------------------
class QuarterCircleSpec(_Section):
    """The paper's law (Sect. 9.2): node i at x1_i goes to angle theta_i = (pi/2) x1_i / L on a circle.

    gradients: none (positions only), follow (Eq. 33), keep_taper (Eq. 34), straighten (Eq. 35).
    """

    radius_m: PositiveFloat = 0.25
    gradients: Literal["none", "follow", "keep_taper", "straighten"] = "follow"


class KeyframesSpec(_Section):
    shapes: str  # a shapes.json (NodalFrames), relative to the plan file
    frames: list[int] | Literal["all"] = "all"
    # default: the photos' own times (shapes.json, from frames.csv), shifted to start at 0 and scaled
    # to motion.duration_s when that is given; photos without times are spread evenly over duration_s
    times_s: list[float] | None = None
    # polar: spline lengths and angles of chords and gradients (no spurious shortening of a rotating
    # body between keyframes); cartesian: spline the nodal coordinates component-wise
    interpolation: Literal["polar", "cartesian"] = "polar"


class MotionSpec(_Section):
    duration_s: PositiveFloat | None = None  # required for quarter_circle; keyframes: see KeyframesSpec.times_s
    quarter_circle: QuarterCircleSpec | None = None
    keyframes: KeyframesSpec | None = None
    profile: Literal["paper_quadratic", "minimum_jerk", "cubic"] = "paper_quadratic"

    @model_validator(mode="after")
    def _one_law(self) -> "MotionSpec":
        if (self.quarter_circle is None) == (self.keyframes is None):
            raise ValueError("give exactly one of quarter_circle or keyframes")
        if self.quarter_circle is not None and self.duration_s is None:
            raise ValueError("the quarter_circle motion needs duration_s (s)")
        return self


# --- constraints ----------------------------------------------------------------------------------
Quantity = Literal["position", "r_x", "r_y"]
SHORTHANDS = {
    "all_positions": ("position",),
    "positions_and_gradients": ("position", "r_x", "r_y"),
    "all": ("position", "r_x", "r_y"),
}


class ConstraintSet(_Section):
    nodes: list[PositiveInt] | Literal["all"] = "all"  # 1-based; 'all' = every node that is not a support
    quantities: list[Quantity] | Literal["all_positions", "positions_and_gradients", "all"] = "all"

    def quantity_list(self) -> tuple[str, ...]:
        return SHORTHANDS[self.quantities] if isinstance(self.quantities, str) else tuple(self.quantities)


# --- output, solver -------------------------------------------------------------------------------
class OutputSpec(_Section):
    sample_interval_s: PositiveFloat = 1e-5
    # figures of the run (the paper's Figs. 7-12, 15-23 analogues): off unless asked, they cost ~0.1 s
    # each plus matplotlib's import (0.45 s); `msc control --figures png|svg|pdf|none` overrides both
    plots: bool = False
    figures: Literal["png", "svg", "pdf"] = "png"  # format of the plots (PNG at 300 dpi)
    csv: bool = True


class SolverSpec(_Section):
    time_step_s: PositiveFloat = 1e-4  # partially constrained integration (and the forward check by default)
    forward_time_step_s: PositiveFloat | None = None  # forward check step; default time_step_s
    rho_inf: float = Field(0.5, ge=0.0, le=1.0)
    forward_check: bool = True
    newton_tolerance: PositiveFloat = 1e-10


# --- pressure (declared here; the stage lives in pipeline/pressure.py) ---------------------------
class ChamberSpec(_Section):
    x1_start_m: float
    x1_end_m: float
    offset_m: float  # cavity centre from the centreline, + towards +x2
    height_m: float
    line: str = "main"
    polygon_m: list[tuple[float, float]] | None = None  # alternative to the rectangle, reference coords


class PressurePointSpec(_Section):
    x1_m: float
    face: Literal["top", "bottom"]
    patch_length_m: float | None = None


class FitSpec(_Section):
    """pressure.method fit: the pressures solved as the unknowns with the model in the loop."""

    # what the photos are compared with: the node positions (default) or the reconstructed point
    # cloud itself (its least-squares metric, stored per frame in shapes.json)
    fit_to: Literal["positions", "points"] = "positions"
    # weight of the gradient residuals (r_x, r_y times the element length, m) against the positions
    gradient_weight: float = Field(0.0, ge=0.0)
    # the dynamic fit: a schedule p(t) whose pressure-only simulation passes through the keyframes at
    # their times (false: the quasi-static fit alone, for photos taken at rest)
    dynamic: bool = True
    knots_per_interval: PositiveInt = 3  # cubic B-spline pieces of p(t) between two keyframes
    smoothness: float = Field(1e-3, ge=0.0)  # weight of the curvature penalty of p(t)
    max_iterations: PositiveInt = 40
    # a keyframe whose best residual RMS is above this (default 1 % of L) is reported unreachable
    reachable_tolerance_m: PositiveFloat | None = None


class PressureSection(_Section):
    # fit (default for keyframe motions): pressures that make the model pass through the photographed
    # shapes; project (default for the paper's quarter circle): the paper's Eq. 26-31 least squares
    method: Literal["fit", "project"] | None = None
    fit: FitSpec = FitSpec()
    mode: Literal["shared", "per_line", "space_dependent"] = "shared"
    chambers: list[ChamberSpec] = []
    points: list[PressurePointSpec] = []
    min_pa: float | None = None
    max_pa: float | None = None
    max_rate_pa_s: float | None = None
    # euclidean: the paper's least squares |Q_sd - beta p| (Eq. 29); compliance: minimize the node
    # displacement the unexplained force would cause, |S K^-1 (Q_sd - beta p)| (see docs/pressure.md)
    weighting: Literal["euclidean", "compliance"] = "euclidean"
    forward_check: bool = True


# --- the plan -------------------------------------------------------------------------------------
class Plan(_Section):
    body: BodySpec
    reference: Literal["straight", "tapered"] | ShapesReference | None = None
    supports: SupportsSpec = SupportsSpec()
    motion: MotionSpec
    constraints: (
        Literal["all_positions", "positions_and_gradients", "all"] | ConstraintSet | list[ConstraintSet] | None
    ) = None
    output: OutputSpec = OutputSpec()
    solver: SolverSpec = SolverSpec()
    pressure: PressureSection | None = None
    #: folder of the plan file: relative paths (shapes.json) are resolved against it. Not a YAML field.
    base_dir: str = "."

    @property
    def pressure_method(self) -> str | None:
        """The pressure method in effect: the plan's, or fit for keyframe motions and project otherwise."""
        if self.pressure is None:
            return None
        if self.pressure.method is not None:
            return self.pressure.method
        return "fit" if self.motion.keyframes is not None and self.pressure.mode != "space_dependent" else "project"

    @property
    def sagged_reference(self) -> bool:
        """Whether the stress-free reference must be computed from a rest photo taken under gravity."""
        if not isinstance(self.reference, ShapesReference):
            return False
        flag = self.reference.sagged_by_gravity
        return bool(self.body.gravity if flag is None else flag and self.body.gravity)

    @property
    def reference_kind(self) -> str:
        if isinstance(self.reference, ShapesReference):
            return "shapes"
        if self.reference is not None:
            return self.reference
        return "tapered" if self.body.taper is not None else "straight"

    def resolve(self, relative: str) -> Path:
        p = Path(relative)
        return p if p.is_absolute() else Path(self.base_dir) / p

    def constraint_sets(self) -> list[ConstraintSet]:
        """The constraints as explicit sets; the default follows the motion's targets."""
        c = self.constraints
        if c is None:
            qc = self.motion.quarter_circle
            c = "all_positions" if qc is not None and qc.gradients == "none" else "positions_and_gradients"
        if isinstance(c, str):
            return [ConstraintSet(nodes="all", quantities=c)]
        if isinstance(c, ConstraintSet):
            return [c]
        return list(c)


# --- loading and error messages ------------------------------------------------------------------
def _line_of(root: yaml.Node | None, loc: tuple) -> int | None:
    """1-based line of the deepest YAML node that a pydantic error location reaches."""
    node, line = root, (root.start_mark.line + 1 if root is not None else None)
    for part in loc:
        if isinstance(node, yaml.MappingNode):
            for key, value in node.value:
                if key.value == part:
                    line = key.start_mark.line + 1  # the key: right for unknown fields
                    node = value
                    if not isinstance(value, (yaml.MappingNode, yaml.SequenceNode)):
                        line = value.start_mark.line + 1
                    break
            # a union member tag (for example 'ConstraintSet') matches no key: skip it
        elif isinstance(node, yaml.SequenceNode) and isinstance(part, int):
            if 0 <= part < len(node.value):
                node = node.value[part]
                line = node.start_mark.line + 1
    return line


def _field_path(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part[:1].isupper() or "[" in part or part in ("str", "int", "float", "literal['all']") or part.startswith(
            ("literal[", "function-")
        ):
            continue  # pydantic's union member tags
        else:
            out += ("." if out else "") + part
    return out or "(top level)"


def _message(path: Path, root, problems: list[tuple[tuple, str]]) -> str:
    lines = []
    for loc, msg in problems:
        line = _line_of(root, loc)
        where = f"{path}:{line}" if line is not None else str(path)
        lines.append(f"{where}: {_field_path(loc)}: {msg}")
    return "invalid plan\n" + "\n".join(dict.fromkeys(lines))


def _semantic_problems(plan: Plan) -> list[tuple[tuple, str]]:
    """Checks that need more than one field: node numbers against the mesh, taper vs reference."""
    problems = []
    n_nodes = plan.body.elements + 1
    for key in ("clamped", "pinned"):
        for i, n in enumerate(getattr(plan.supports, key)):
            if n > n_nodes:
                problems.append((("supports", key, i), f"node {n} does not exist: the body has nodes 1..{n_nodes}"))
    if not plan.supports.clamped and not plan.supports.pinned:
        problems.append((("supports",), "the body needs at least one support (clamped or pinned node)"))
    c = plan.constraints
    sets = [c] if isinstance(c, ConstraintSet) else (list(c) if isinstance(c, list) else [])
    for k, s in enumerate(sets):
        loc = ("constraints",) + ((k,) if isinstance(c, list) else ())
        if isinstance(s.nodes, list):
            for i, n in enumerate(s.nodes):
                if n > n_nodes:
                    problems.append((loc + ("nodes", i), f"node {n} does not exist: the body has nodes 1..{n_nodes}"))
    qc = plan.motion.quarter_circle
    if qc is not None and qc.gradients == "none":
        for k, s in enumerate(plan.constraint_sets()):
            if set(s.quantity_list()) - {"position"}:
                problems.append(
                    (("constraints",), "the quarter_circle motion has gradients: none, so only positions can be "
                     "constrained; set motion.quarter_circle.gradients (follow, keep_taper, straighten)")
                )
                break
    if plan.reference == "tapered" and plan.body.taper is None:
        problems.append((("reference",), "reference: tapered needs body.taper {root_height_m, tip_height_m}"))
    if qc is not None and qc.gradients == "keep_taper" and plan.reference_kind == "straight":
        pass  # keep_taper on a straight beam is Eq. 33: allowed
    kf = plan.motion.keyframes
    duration = plan.motion.duration_s
    if kf is not None and kf.times_s is not None:
        t = kf.times_s
        if any(b <= a for a, b in zip(t, t[1:])):
            problems.append((("motion", "keyframes", "times_s"), "keyframe times must increase strictly"))
        elif abs(t[0]) > 1e-12 or (duration is not None and abs(t[-1] - duration) > 1e-9):
            problems.append((("motion", "keyframes", "times_s"), "keyframe times must run from 0 to motion.duration_s"))
        duration = t[-1] if duration is None else duration
    if duration is not None:  # otherwise the photo times decide, checked when the shapes are read
        if plan.output.sample_interval_s > duration:
            problems.append((("output", "sample_interval_s"), "the sample interval is longer than the motion"))
        if plan.solver.time_step_s > duration:
            problems.append((("solver", "time_step_s"), "the time step is longer than the motion"))
    pr = plan.pressure
    if pr is not None and pr.method == "fit" and pr.mode == "space_dependent":
        problems.append((("pressure", "method"), "method fit solves for chamber pressures: use mode shared or "
                         "per_line, or method project for space-dependent face pressures"))
    if pr is not None and pr.method == "fit" and kf is None:
        problems.append((("pressure", "method"), "method fit fits the pressure to photographed keyframes: "
                         "the motion needs keyframes (or use method project)"))
    return problems


def parse_plan(text: str, path: str | Path = "<plan>") -> Plan:
    """Validate YAML text as a plan; relative paths resolve against the folder of ``path``."""
    path = Path(path)
    try:
        root = yaml.compose(text)
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f":{mark.line + 1}" if mark is not None else ""
        raise PlanError(f"invalid plan\n{path}{line}: not valid YAML: {getattr(exc, 'problem', exc)}") from None
    if not isinstance(data, dict):
        raise PlanError(f"invalid plan\n{path}: the plan must be a YAML mapping with sections body, motion, ...")
    if "base_dir" in data:
        raise PlanError(_message(path, root, [(("base_dir",), "not a plan field")]))
    data = dict(data, base_dir=str(path.parent))
    try:
        plan = Plan.model_validate(data)
    except ValidationError as exc:
        problems = [(tuple(e["loc"]), e["msg"]) for e in exc.errors()]
        raise PlanError(_message(path, root, problems)) from None
    problems = _semantic_problems(plan)
    if problems:
        raise PlanError(_message(path, root, problems))
    return plan


def load_plan(path: str | Path) -> Plan:
    """Read and validate a plan.yaml; raises PlanError (file, field, line) on any problem."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise PlanError(f"cannot read plan {path}: {exc.strerror or exc}") from None
    return parse_plan(text, path)


def plan_inputs(plan: Plan) -> dict[str, Any]:
    """Files a plan reads besides itself (for provenance logs)."""
    out = {}
    if isinstance(plan.reference, ShapesReference):
        out["reference_shapes"] = str(plan.resolve(plan.reference.shapes))
    if plan.motion.keyframes is not None:
        out["keyframes_shapes"] = str(plan.resolve(plan.motion.keyframes.shapes))
    return out
