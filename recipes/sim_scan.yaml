# Scan only: the simulated cell's laser passes over the brace.
#   pipeline run recipes/sim_scan.yaml
#   pipeline scan recipes/sim_scan.yaml --out scan.ply [--render cell.png]
# The robot backend sim_ur5 carries the world; its scene: block holds the brace, the housing poses
# (pose0/1/2 + perturbation), the horn in its nest and the scanner mount with its calibration error
# (docs/simulation.md).
schema_version: 3
name: sim_scan
seed: 3
variant:
  name: default
  side: left
cell:
  robot:
    plugin: sim_ur5
    params:
      scene:
        housing_pose: pose1
        perturb_xy_mm: 1.0
        perturb_yaw_deg: 5.0
        scanner_calibration_error: [0.3, -0.2, 0.1, 0.0, 0.0, 0.2]   # mm, mm, mm, deg, deg, deg
  ft_sensor:
    plugin: sim_gamma      # the guard watches it (a recipe with a robot needs a guard)
  line_scanner:
    plugin: sim_laser
    params:
      profile_pitch_mm: 0.1
      scan_speed_mm_s: 100.0
guard:
  plugin: wrench_guard
stages:
  - {kind: scanner, plugin: line_scan, name: scan}
