"""The simulated PLCs (``sim_plc``): master PLC, slave PLC and the UR controller's registers as Modbus/TCP
servers running PLC-style programs (:mod:`.peers`, :mod:`.cell`), the conveyor their handshakes drive in line
mode (:mod:`.conveyor`) and ``pipeline serve sim-cell`` (:mod:`.serve`). The Modbus clients and the server
they answer through are cellio's (:mod:`earphone_plugins.cellio.link`, :mod:`earphone_plugins.cellio.mbserver`).
"""
