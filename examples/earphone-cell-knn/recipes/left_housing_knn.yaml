# The full simulated assembly of recipes/left_housing.yaml with the θ regressor replaced by this package's
# knn_theta: scan -> match -> k-NN θ model -> six phases.
#   pipeline run examples/earphone-cell-knn/recipes/left_housing_knn.yaml
# The model is trained on the same nine taught files as the left contact_gpr model:
#   pipeline train --method knn_theta --param k=3 --out examples/earphone-cell-knn/recipes/models/left_knn_theta.npz \
#     --data recipes/models/taught/left_pose0_rho0.3.csv ... (the nine recipes/models/taught/left_*.csv)
extends: ../../../recipes/left_housing.yaml
schema_version: 3
name: left_housing_knn
stages:
  - {name: theta, plugin: knn_theta, params: {model: models/left_knn_theta.npz}}
