"""A UR controller emulator that the unmodified ur_rtde library connects to and drives: RTDE v2 (30004),
the control script's model (30003), the dashboard server (29999), with ``sim_ur5``'s MuJoCo arm behind it
(``pipeline serve ur-controller``; docs/hardware.md)."""
