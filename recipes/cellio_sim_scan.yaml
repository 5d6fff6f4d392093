# The scan recipe with the line's Modbus side: every run starts the simulated master PLC,
# slave PLC and UR registers as pymodbus servers on 127.0.0.1 (ephemeral ports) and the
# scanner stage waits for the brace and drives the ball screw over TCP.
#   pipeline run recipes/cellio_sim_scan.yaml
extends: sim_scan.yaml
schema_version: 3
name: cellio_sim_scan
cell:
  plc:
    plugin: sim_plc
    params:
      behaviour:
        brace_delay_s: 0.02     # master PLC announces the brace this long after start
        scan_travel_s: 0.03     # slave PLC ball-screw pass (wall time)
      register_map:
        addressing_base: 0
        pose_encoding: fixed_0p1mm_mrad
stages:
  - {kind: scanner, plugin: line_scan, name: scan, params: {plc_timeout_s: 5.0}}
