# Regression: a new variant written as a recipe only (no new code): a smaller horn (8 mm) in a
# housing hole of 8.15 mm (0.15 mm diametral clearance instead of the default 0.10 mm).
extends: ../left_housing.yaml
schema_version: 3
name: regression_small_horn
variant:
  name: small_horn
  horn: {diameter_mm: 8.0, height_mm: 3.5}
  housing: {hole_diameter_mm: 8.15}
expect:
  success: true
  cycle_time_s_max: 6.0
  peak_force_n_max: 60.0
  theta_error_deg_max: 20.0   # phase II θ against the sim's truth (measured 4-11° with the wobble probe)
  safety_events_forbidden: true
