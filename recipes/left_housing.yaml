# Assemble the horn into the LEFT housing of the simulated brace (bead towards the housing's left side).
#   pipeline run recipes/left_housing.yaml
# The theta model was taught in this cell; regenerate it with (docs/assembly.md, "Models"):
#   pipeline teach recipes/left_housing.yaml --out recipes/models/left_taught.csv --pose 0
#   pipeline train --data recipes/models/left_taught.csv --method adaboost_gpr --out recipes/models/left_adaboost_gpr.npz
extends: base.yaml
schema_version: 1
name: left_housing
variant:
  side: left
stages:
  - {kind: regressor, plugin: contact_gpr, name: theta, params: {model: models/left_contact_gpr.npz}}
