"""From the planned motion to air pressure (paper Sect. 8, Eq. 19-32, and beyond: the fit).

* ``layout``: pressure channels (chambers, face patches) and their generalized forces, linear in q;
* ``projection``: the paper's route, least squares of the inverse dynamics' actuation forces;
* ``fit``: pressures solved as the unknowns with the model in the loop (quasi-static and dynamic);
* ``stage``: ``pressure_stage``, which runs one method and checks it by a forward simulation with the
  pressure alone; ``outputs``: pressure.csv, pressure.json, figures.
"""

from .layout import (
    BOUNDARY_GAUSS_POINTS,
    ROTATE_LEFT,
    ROTATE_RIGHT,
    PressureLayout,
    boundary_blocks,
    boundary_matrix,
    build_layout,
    chamber_blocks,
    chamber_matrix,
    chamber_polygon,
    face_patch_blocks,
    face_patch_matrix,
    linear_columns,
    polygon_area,
    rectangle_polygon,
    split_at_element_borders,
)
from .outputs import pressure_csv_text, pressure_summary, write_pressure_outputs
from .projection import (
    RESIDUAL_FLOOR,
    bounded_pressures,
    compliance_weighting,
    least_squares_pressures,
    relative_residual,
)
from .stage import DEFAULT_FORWARD_STEPS, PressureResult, forward_pressure_only, pressure_stage

__all__ = [
    "BOUNDARY_GAUSS_POINTS", "DEFAULT_FORWARD_STEPS", "PressureLayout", "PressureResult", "RESIDUAL_FLOOR",
    "ROTATE_LEFT", "ROTATE_RIGHT", "boundary_blocks", "boundary_matrix", "bounded_pressures", "build_layout",
    "chamber_blocks", "chamber_matrix", "chamber_polygon", "compliance_weighting", "face_patch_blocks",
    "face_patch_matrix", "forward_pressure_only", "least_squares_pressures", "linear_columns", "polygon_area",
    "pressure_csv_text", "pressure_stage", "pressure_summary", "rectangle_polygon", "relative_residual",
    "split_at_element_borders", "write_pressure_outputs",
]
