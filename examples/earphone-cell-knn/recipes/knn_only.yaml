# Uses only the example plugin's stage: no robot, so no guard is required.
schema_version: 3
name: knn_only
stages:
  - kind: regressor
    plugin: knn_theta
    params:
      data: taught.csv
      k: 3
