# The line: a stream of braces through the real handshakes, both housings of every brace
# assembled from its one scan (recipes/brace.yaml), the conveyor exchanging braces in exchange_s.
#   pipeline run recipes/line.yaml                       # 10 braces, 20 assemblies
#   pipeline run recipes/line.yaml --set line.braces=3
#   pipeline run recipes/line.yaml --dashboard 127.0.0.1:8050   # with the live page
# report.json's `line` object has the takt, the intervals, each assembly's cycle and the failures with their
# replay commands; OUT/line_timeline.png the timeline of one brace (docs/line.md).
extends: brace.yaml
schema_version: 3
name: line
line:
  braces: 10
  # a pallet conveyor's index: the assembled brace leaves, the next one arrives and is located (s)
  exchange_s: 1.0
  on_failure: continue
