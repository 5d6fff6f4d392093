# Regression: a larger scanner-to-robot calibration error (0.95 mm, 1° yaw) that the force strategy
# (phases I-V) must absorb: the paper's "position errors caused by the 3D sensor".
extends: ../left_housing.yaml
schema_version: 3
name: regression_scanner_error
cell:
  robot:
    params:
      scene:
        scanner_calibration_error: [0.9, 0.3, 0.0, 0.0, 0.0, 1.0]   # mm, mm, mm, deg, deg, deg
expect:
  success: true
  cycle_time_s_max: 6.0
  peak_force_n_max: 60.0
  theta_error_deg_max: 20.0   # phase II θ against the sim's truth (measured 4-11° with the wobble probe)
  safety_events_forbidden: true
