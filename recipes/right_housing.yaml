# Assemble the horn into the RIGHT housing of the simulated brace (bead towards the housing's right side).
#   pipeline run recipes/right_housing.yaml
# The theta model is taught on the right housing; how to regenerate it: docs/assembly.md, "Models".
extends: base.yaml
schema_version: 3
name: right_housing
variant:
  side: right
stages:
  - {name: theta, plugin: gpr, params: {model: models/right_phase2_gpr.npz}}
