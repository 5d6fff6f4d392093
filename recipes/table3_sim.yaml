# Table III in the simulated cell: `pipeline teach` on sim_ur5 + sim_gamma, the housing
# located by the laser scan and the surface matcher, as the paper does (Section IV-B).
#   pipeline table3 recipes/table3_sim.yaml --source cell      # teaches 4 sets, then evaluates
#   pipeline teach recipes/table3_sim.yaml --out pose0.csv --pose 0
# table3 --source cell sets cell.robot.params.scene.housing_pose to pose0/pose1/pose2 per data set.
schema_version: 3
name: table3_sim
extends: table3.yaml
seed: 5
cell:
  robot:
    plugin: sim_ur5
    params:
      scene: {housing_pose: pose0}
  ft_sensor:
    plugin: sim_gamma
  line_scanner:
    plugin: sim_laser
guard:
  plugin: wrench_guard
stages:
  - {kind: scanner, plugin: line_scan, name: scan}
  - {kind: matcher, plugin: surface_match, name: match}
