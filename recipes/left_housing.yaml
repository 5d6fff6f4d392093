# Assemble the horn into the LEFT housing of the simulated brace (bead towards the housing's left side).
#   pipeline run recipes/left_housing.yaml
# The theta model is taught on the left housing; how to regenerate it: docs/assembly.md, "Models".
extends: base.yaml
schema_version: 3
name: left_housing
variant:
  side: left
stages:
  - {name: theta, plugin: gpr, params: {model: models/left_phase2_gpr.npz}}
