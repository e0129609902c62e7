# Demo plan: the PneuNet-sized actuator photographed in sample_images/pneunet/ should move through the
# five photographed shapes in 0.1 s, rest to rest, and msc says what chamber pressure does it.
# `examples/demo.sh` reconstructs the photos into RUN/shapes.json, copies this plan next to it and
# runs `msc control RUN/plan.yaml --out RUN`, so relative paths below resolve inside the run folder.
body:
  length_m: 0.112            # the rest length given to `msc reconstruct --length`
  height_m: 0.0153           # parametric height H: the rest thickness `msc reconstruct` reports
  width_m: 0.015
  elements: 8
  material: {youngs_modulus_pa: 1.2e6, poissons_ratio: 0.495, density_kg_m3: 1130,
             viscosity_pa_s: 1000, law: plane_stress, poisson_split: true}   # silicone, paper Sect. 9.4
  gravity: true
reference: {shapes: shapes.json, frame: 0}     # the rest photo is the stress-free geometry
supports: {clamped: [1]}                       # the clamped end (node 1)
motion:
  duration_s: 0.1            # a fast inflation, as in the paper's small-actuator case (Sect. 9.4)
  keyframes: {shapes: shapes.json, frames: all}   # photo k is reached at k * 25 ms
constraints: positions_and_gradients
output: {sample_interval_s: 1.0e-4}
solver: {time_step_s: 2.0e-4, rho_inf: 0.5, forward_check: true}
pressure:
  mode: shared               # one supply line feeds every chamber
  weighting: compliance      # fit the pressure that bends the body closest to the photos (docs/pressure.md)
  # one cavity per element in the pleated (top, +x2) half of the body, as in the paper's Fig. 5
  chambers:
    - {x1_start_m: 0.0014, x1_end_m: 0.0126, offset_m: 0.0038, height_m: 0.0046}
    - {x1_start_m: 0.0154, x1_end_m: 0.0266, offset_m: 0.0038, height_m: 0.0046}
    - {x1_start_m: 0.0294, x1_end_m: 0.0406, offset_m: 0.0038, height_m: 0.0046}
    - {x1_start_m: 0.0434, x1_end_m: 0.0546, offset_m: 0.0038, height_m: 0.0046}
    - {x1_start_m: 0.0574, x1_end_m: 0.0686, offset_m: 0.0038, height_m: 0.0046}
    - {x1_start_m: 0.0714, x1_end_m: 0.0826, offset_m: 0.0038, height_m: 0.0046}
    - {x1_start_m: 0.0854, x1_end_m: 0.0966, offset_m: 0.0038, height_m: 0.0046}
    - {x1_start_m: 0.0994, x1_end_m: 0.1106, offset_m: 0.0038, height_m: 0.0046}
  min_pa: 0
  max_pa: 500000
  forward_check: true
