# The demo's uncertainty as a sweep.yaml: what `msc sweep --uncertainty runs/demo/plan.yaml
# --photo-noise-px 0.5 --material-cv 0.1 --samples 200` runs. Every run reconstructs the photos with its
# own 0.5 px of noise on the extracted points (independent per point) and scales Young's modulus by a
# lognormal factor with a 10 % coefficient of variation (Latin hypercube); run 0 is the plan as it is.
#   msc sweep examples/sweep/demo_uncertainty.yaml --out runs/demo_sweep
# The band is then in results.parquet (pressure_pa per run); `--uncertainty` also writes pressure_band.csv/png.
plan: ../../sample_images/pneunet_ramp/plan.yaml   # its shapes.json is replaced by the photos below
photos:
  folder: ../../sample_images/pneunet_ramp
  elements: 16                                       # as `msc reconstruct ... --elements 16`
  extract: {length_m: 0.112}                         # as `--length 0.112`
  noise_correlation_px: 0                            # 0: independent per point; e.g. 30: a smooth error
design: {kind: latin_hypercube, samples: 200, seed: 0, nominal: true}
parameters:
  - {path: photo_noise_px, value: 0.5}
  - path: body.material.youngs_modulus_pa
    name: youngs_modulus_factor
    scale: true
    distribution: {kind: lognormal, cv: 0.1}
collect:
  summary: [max_pressure_pa, min_pressure_pa, pressure_residual, pressure_tracking_error_m, keyframe_error_m]
  pressure_schedule: true
