# Regression: the left housing in the paper's Pose 2, with the base recipe's scanner error.
# Fails CI if the cell stops assembling it, slows down, pushes harder, or trips the guard.
extends: ../left_housing.yaml
schema_version: 3
name: regression_left_pose2
cell:
  robot:
    params: {scene: {housing_pose: pose2}}
expect:
  success: true
  cycle_time_s_max: 6.0
  peak_force_n_max: 60.0
  theta_error_deg_max: 20.0   # phase II θ against the sim's truth (measured 4-11° with the wobble probe)
  match_score_min: 0.9
  safety_events_forbidden: true
