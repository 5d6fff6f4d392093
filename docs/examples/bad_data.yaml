schema_version: 3
name: bad_data
stages:
  - {kind: regressor, plugin: knn_theta, params: {data: bad_data.csv}}
