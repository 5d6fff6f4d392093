# A hardware cell block (docs/hardware.md): a CB3 UR5 through ur_rtde, an ATI Net F/T, the line's PLCs
# over Modbus TCP with the PC as their only client. `pipeline validate` checks it without connecting.
schema_version: 3
name: hardware_cell
cell:
  robot:
    plugin: ur_rtde
    params: {host: 192.168.1.10, controller: cb3, control_rate_hz: 125, payload_kg: 0.35, payload_cog_m: [0, 0, 0.04]}
  ft_sensor:
    plugin: netft
    params: {host: 192.168.1.1, sensor_model: gamma_si_130_10, rdt_rate_hz: 1000, bias_on_start: true}
  plc:
    plugin: modbus_plc
    params:
      master: {host: 192.168.1.20, port: 502, unit_id: 1}
      slave:  {host: 192.168.1.21, port: 502, unit_id: 1}
      # no robot: the PC drives the arm through ur_rtde and is the PLCs' only client
      register_map: {addressing_base: 0, pose_encoding: fixed_0p1mm_mrad}
      timing: {timeout_s: 0.15, retries: 1, heartbeat_timeout_s: 3.0, pc_heartbeat_period_s: 0.1}
guard:
  plugin: wrench_guard
stages:
  - {kind: regressor, plugin: contact_gpr, name: theta, params: {model: ../../recipes/models/left_contact_gpr.npz}}
