# A new earphone variant, written as a recipe only: a smaller horn in a slightly looser hole.
# It inherits the cell, the guard and the stages from the left-housing recipe.
extends: ../../recipes/left_housing.yaml
schema_version: 3
name: my_variant
variant:
  name: my_variant
  horn: {diameter_mm: 8.0, height_mm: 3.5}
  housing: {hole_diameter_mm: 8.15}
