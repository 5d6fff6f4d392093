"""The RTDE variables a UR controller offers, with their RTDE types (UR's RTDE guide), and their packing.

Outputs are what ur_rtde's RTDEReceiveInterface and RTDEControlInterface subscribe to; inputs are the
general-purpose registers and the I/O fields RTDEControlInterface and RTDEIOInterface write.
"""

from __future__ import annotations

import struct
from typing import Any

FORMATS = {"DOUBLE": ">d", "INT32": ">i", "UINT32": ">I", "UINT64": ">Q", "UINT8": ">B", "BOOL": ">?",
        "VECTOR6D": ">6d", "VECTOR3D": ">3d", "VECTOR6INT32": ">6i", "VECTOR6UINT32": ">6I"}

OUTPUT_TYPES: dict[str, str] = {
    "timestamp": "DOUBLE", "target_q": "VECTOR6D", "target_qd": "VECTOR6D", "target_qdd": "VECTOR6D",
    "target_current": "VECTOR6D", "target_moment": "VECTOR6D", "actual_q": "VECTOR6D", "actual_qd": "VECTOR6D",
    "actual_qdd": "VECTOR6D", "actual_current": "VECTOR6D", "actual_moment": "VECTOR6D",
    "joint_control_output": "VECTOR6D", "actual_TCP_pose": "VECTOR6D", "actual_TCP_speed": "VECTOR6D",
    "actual_TCP_force": "VECTOR6D", "target_TCP_pose": "VECTOR6D", "target_TCP_speed": "VECTOR6D",
    "actual_digital_input_bits": "UINT64", "joint_temperatures": "VECTOR6D", "actual_execution_time": "DOUBLE",
    "robot_mode": "INT32", "joint_mode": "VECTOR6INT32", "safety_mode": "INT32",
    "actual_tool_accelerometer": "VECTOR3D", "speed_scaling": "DOUBLE", "target_speed_fraction": "DOUBLE",
    "actual_momentum": "DOUBLE", "actual_main_voltage": "DOUBLE", "actual_robot_voltage": "DOUBLE",
    "actual_robot_current": "DOUBLE", "actual_joint_voltage": "VECTOR6D", "actual_digital_output_bits": "UINT64",
    "runtime_state": "UINT32", "robot_status_bits": "UINT32", "safety_status_bits": "UINT32",
    "standard_analog_input0": "DOUBLE", "standard_analog_input1": "DOUBLE", "standard_analog_output0": "DOUBLE",
    "standard_analog_output1": "DOUBLE", "ft_raw_wrench": "VECTOR6D", "payload": "DOUBLE",
    "payload_cog": "VECTOR3D", "payload_inertia": "VECTOR6D", "output_bit_registers0_to_31": "UINT32",
    "output_bit_registers32_to_63": "UINT32", "safety_status": "INT32",
    "actual_robot_energy_consumed": "DOUBLE", "actual_robot_braking_energy_dissipated": "DOUBLE",
}
OUTPUT_TYPES.update({f"output_int_register_{i}": "INT32" for i in range(48)})
OUTPUT_TYPES.update({f"output_double_register_{i}": "DOUBLE" for i in range(48)})

#: outputs that appeared after 3.0 / 5.0: name -> (first CB3 minor or None if never on CB3, first e-Series minor)
OUTPUT_SINCE: dict[str, tuple[int | None, int]] = {
    "ft_raw_wrench": (None, 9), "payload": (11, 5), "payload_cog": (11, 5), "payload_inertia": (15, 11),
    "safety_status": (10, 4), "actual_robot_energy_consumed": (None, 15),
    "actual_robot_braking_energy_dissipated": (None, 15),
}

INPUT_TYPES: dict[str, str] = {
    "standard_digital_output_mask": "UINT8", "standard_digital_output": "UINT8",
    "configurable_digital_output_mask": "UINT8", "configurable_digital_output": "UINT8",
    "tool_digital_output_mask": "UINT8", "tool_digital_output": "UINT8",
    "standard_analog_output_mask": "UINT8", "standard_analog_output_type": "UINT8",
    "standard_analog_output_0": "DOUBLE", "standard_analog_output_1": "DOUBLE",
    "speed_slider_mask": "UINT32", "speed_slider_fraction": "DOUBLE",
    "input_bit_registers0_to_31": "UINT32", "input_bit_registers32_to_63": "UINT32",
    "external_force_torque": "VECTOR6D",
}
INPUT_TYPES.update({f"input_int_register_{i}": "INT32" for i in range(48)})
INPUT_TYPES.update({f"input_double_register_{i}": "DOUBLE" for i in range(48)})
INPUT_TYPES.update({f"input_bit_register_{i}": "BOOL" for i in range(64, 128)})


def unpack_value(rtde_type: str, data: bytes, offset: int) -> tuple[Any, int]:
    fmt = FORMATS[rtde_type]
    values = struct.unpack_from(fmt, data, offset)
    offset += struct.calcsize(fmt)
    return (list(values) if rtde_type.startswith("VECTOR") else values[0]), offset


def offered(name: str, major: int, minor: int) -> bool:
    """Whether a controller of this version offers output ``name``."""
    if name not in OUTPUT_TYPES:
        return False
    since = OUTPUT_SINCE.get(name)
    if since is None:
        return True
    first = since[0] if major == 3 else since[1]
    return first is not None and minor >= first
