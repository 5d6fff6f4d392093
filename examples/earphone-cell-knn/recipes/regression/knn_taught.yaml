# The example package's own regression recipe: collected by earphone-cell's pytest plugin
# (`pytest recipes/regression` from this folder), exactly as a third-party package tests its stages.
extends: ../knn_only.yaml
schema_version: 3
name: knn_taught
expect:
  success: true
  safety_events_forbidden: true
