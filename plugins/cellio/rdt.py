"""ATI Net F/T RDT wire format (UDP port 49152), shared by the client and the emulator."""

from __future__ import annotations

import struct

RDT_PORT = 49152
RDT_HEADER = 0x1234
CMD_STOP = 0x0000
CMD_START_REALTIME = 0x0002
CMD_START_BUFFERED = 0x0003
CMD_SET_SOFTWARE_BIAS = 0x0042
REQUEST = struct.Struct(">HHI")  # header, command, sample count (0 = infinite)
RECORD = struct.Struct(">IIIiiiiii")  # rdt_sequence, ft_sequence, status, Fx Fy Fz Tx Ty Tz (counts)
SEQ_MOD = 1 << 32


def request(command: int, count: int = 0) -> bytes:
    return REQUEST.pack(RDT_HEADER, command, count)


def seq_delta(new: int, last: int) -> int:
    """Forward distance from ``last`` to ``new`` modulo 2**32; <= 0 means old or duplicate."""
    d = (new - last) % SEQ_MOD
    return d if d < SEQ_MOD // 2 else d - SEQ_MOD
