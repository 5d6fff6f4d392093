# A recipe with three mistakes, used by docs/troubleshooting.md (its commands are run by the tests).
schema_version: 3
name: typo
seed: many
stages:
  - kind: regressor
    plugin: knn_thetta
    params:
      data: ../../examples/earphone-cell-knn/recipes/taught.csv
      kk: 3
