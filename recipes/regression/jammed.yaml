# Regression: a foreign body blocks the left housing's hole 0.5 mm below its opening. The horn cannot
# seat; the run must end in a protective stop (never a forced insertion).
extends: ../left_housing.yaml
schema_version: 3
name: regression_jammed
cell:
  robot:
    params:
      scene: {hole_blocked_depth_mm: {left: 0.5}}
expect:
  success: false
  peak_force_n_max: 100.0
  protective_stop: true
