# Paper Example 1 (Sect. 9.2): straight cantilever bent to a quarter circle (R1 = 0.25 m) in T = 10 ms,
# positions of nodes 2-9 only: partially constrained inverse dynamics.
body:
  length_m: 0.5
  height_m: 0.2
  width_m: 0.015
  elements: 8
  material: {youngs_modulus_pa: 1.2e6, poissons_ratio: 0.495, density_kg_m3: 1130, viscosity_pa_s: 3.0e4,
             law: plane_stress, poisson_split: true}
  gravity: true
reference: straight
supports: {clamped: [1]}
motion:
  duration_s: 0.01
  quarter_circle: {radius_m: 0.25, gradients: none}
  profile: paper_quadratic
constraints: all_positions
output: {sample_interval_s: 1.0e-5}
solver: {time_step_s: 2.0e-5, forward_time_step_s: 2.0e-5, rho_inf: 0.5, forward_check: true}
pressure:
  # The paper gives no chamber geometry (Fig. 5 only shows an offset cavity). Stated layout: one cavity per
  # element over the middle 80 % of it, centred H/4 above the centreline, H/4 high; one shared pressure.
  mode: shared
  chambers:
    - {x1_start_m: 0.00625, x1_end_m: 0.05625, offset_m: 0.05, height_m: 0.05}
    - {x1_start_m: 0.06875, x1_end_m: 0.11875, offset_m: 0.05, height_m: 0.05}
    - {x1_start_m: 0.13125, x1_end_m: 0.18125, offset_m: 0.05, height_m: 0.05}
    - {x1_start_m: 0.19375, x1_end_m: 0.24375, offset_m: 0.05, height_m: 0.05}
    - {x1_start_m: 0.25625, x1_end_m: 0.30625, offset_m: 0.05, height_m: 0.05}
    - {x1_start_m: 0.31875, x1_end_m: 0.36875, offset_m: 0.05, height_m: 0.05}
    - {x1_start_m: 0.38125, x1_end_m: 0.43125, offset_m: 0.05, height_m: 0.05}
    - {x1_start_m: 0.44375, x1_end_m: 0.49375, offset_m: 0.05, height_m: 0.05}
  forward_check: true
