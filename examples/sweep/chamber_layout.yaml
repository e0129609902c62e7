# Which chamber offset and how much stiffness variation: the peak pressure of the paper's Example 2
# (quarter circle in 10 ms) on a 3 x 3 grid of the chambers' offset from the centreline and a scale
# factor on Young's modulus.
#   msc sweep examples/sweep/chamber_layout.yaml --out runs/sweep_layout
plan: ../paper/example2.yaml
design: {kind: grid}
parameters:
  - path: pressure.chambers[*].offset_m     # every chamber: centred 30, 50 or 70 mm above the centreline
    name: chamber_offset_m
    values: [0.03, 0.05, 0.07]
  - path: body.material.youngs_modulus_pa   # the plan's E times 0.9, 1.0, 1.1
    name: stiffness_factor
    scale: true
    values: [0.9, 1.0, 1.1]
collect:
  summary: [max_pressure_pa, min_pressure_pa, pressure_residual, max_tracking_error_m]
  pressure_schedule: true
