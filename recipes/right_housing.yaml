# Assemble the horn into the RIGHT housing of the simulated brace (bead towards the housing's right side).
#   pipeline run recipes/right_housing.yaml
# The theta model was taught in this cell; regenerate it with (docs/assembly.md, "Models"):
#   pipeline teach recipes/right_housing.yaml --out recipes/models/right_taught.csv --pose 0
#   pipeline train --data recipes/models/right_taught.csv --method adaboost_gpr --out recipes/models/right_adaboost_gpr.npz
extends: base.yaml
schema_version: 1
name: right_housing
variant:
  side: right
stages:
  - {kind: regressor, plugin: contact_gpr, name: theta, params: {model: models/right_contact_gpr.npz}}
