# Table III reproduction: teach on Pose 0 at 8 deg, test on Poses 0, 1, 2 at 15 deg.
#   pipeline table3 recipes/table3.yaml                 # analytic contact model (docs/learning.md)
#   pipeline table3 recipes/table3_sim.yaml --source cell   # taught in the simulated cell
# The regressor stages name the methods compared; each loads its model file (made by
# `pipeline train`, or `pipeline table3 ... --update-models`), so `pipeline run` publishes
# theta_model (the last stage's) like any recipe.
schema_version: 3
name: table3
seed: 5
variant:
  name: default
  side: left
stages:
  - {kind: regressor, plugin: svr, name: svr, params: {model: models/table3_svr.npz}}
  - {kind: regressor, plugin: gpr, name: gpr, params: {model: models/table3_gpr.npz}}
  - {kind: regressor, plugin: adaboost_gpr, name: adaboost_gpr, params: {model: models/table3_adaboost_gpr.npz}}
  - {kind: regressor, plugin: contact_gpr, name: contact_gpr, params: {model: models/table3_contact_gpr.npz}}
