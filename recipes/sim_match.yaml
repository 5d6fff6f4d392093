# Scan and match only: the simulated laser scans the brace, surface_match finds both
# housings and the horn, reports their poses, scores and the side-rule rotation.
#   pipeline run recipes/sim_match.yaml      -> runs/sim_match/report.json, extra.matches
extends: sim_scan.yaml
schema_version: 3
name: sim_match
stages:
  - kind: matcher
    plugin: surface_match
    name: match
    params:
      min_score: 0.9          # below it the stage fails: never a silent wrong pose
      ambiguity_max: 0.985    # rival/best score ratio reported as ambiguous
