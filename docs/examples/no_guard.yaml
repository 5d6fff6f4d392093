# Drives a robot without a safety guard: rejected before anything connects.
schema_version: 3
name: no_guard
cell:
  robot: {plugin: sim_ur5}
stages:
  - kind: regressor
    plugin: knn_theta
    params: {data: ../../examples/earphone-cell-knn/recipes/taught.csv}
