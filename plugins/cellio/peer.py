"""One Modbus TCP peer seen from the PC: a pymodbus client with short timeouts, clear errors,
reconnect with backoff after a dropped connection and a heartbeat watch."""

from __future__ import annotations

import logging
import time

from pipeline_core.errors import InfrastructureError

from .params import DEAD_PEER_BUDGET_S, LinkTiming


def quiet_pymodbus() -> None:
    """pymodbus logs every timeout, refused connect and frame dump itself; this link reports
    each fault once, naming the peer. Left alone if the application set a level."""
    log = logging.getLogger("pymodbus.logging")
    if log.level == logging.NOTSET:
        log.setLevel(logging.CRITICAL)


class PeerUnreachable(InfrastructureError):
    """No answer: connection refused, lost or reset, or no reply within the request's timeouts (a dead
    peer). Other InfrastructureErrors of a peer (an exception response, a malformed frame) are answers."""


class HeartbeatWatch:
    """A heartbeat is dead when it stays unchanged across reads spanning ``timeout_s``."""

    def __init__(self, timeout_s: float):
        self.timeout_s = timeout_s
        self.value: int | None = None
        self.t_ref = 0.0
        self.t_last = 0.0

    def observe(self, value: int, now: float) -> float:
        """Record a read; returns how long the value has been seen unchanged (s)."""
        if value != self.value or now - self.t_last > self.timeout_s:
            self.value, self.t_ref = value, now
        self.t_last = now
        return now - self.t_ref


class ModbusPeer:
    """A pymodbus ``ModbusTcpClient`` wrapped so every fault names the peer and what it did."""

    def __init__(self, name: str, host: str, port: int, unit_id: int, timing: LinkTiming):
        from pymodbus.client import ModbusTcpClient

        self.name = name
        self.host, self.port = host, port
        self.label = f"{name} at {host}:{port} (unit {unit_id})"
        self.unit_id = unit_id
        self.timing = timing
        self._rx = b""
        self.heartbeat = HeartbeatWatch(timing.heartbeat_timeout_s)
        self.client = ModbusTcpClient(host, port=port, timeout=timing.timeout_s, retries=timing.retries,
                                      reconnect_delay=0, trace_packet=self._trace, name=name)
        self.stats = {"requests": 0, "reconnects": 0}
        quiet_pymodbus()

    def _trace(self, sending: bool, data: bytes) -> bytes:
        if not sending:
            self._rx = bytes(data)
        return data

    # ------------------------------------------------------------------ connection
    def _may_retry(self, attempt: int, delay: float, t_fail: float) -> bool:
        """Another reconnect only while attempts remain and it can finish inside the dead-peer budget."""
        finish = time.monotonic() + delay + self.timing.timeout_s
        return attempt < self.timing.reconnect_attempts and finish - t_fail <= DEAD_PEER_BUDGET_S

    def connect(self) -> None:
        """Connect, retrying with backoff; raises InfrastructureError if the server is down."""
        delay = self.timing.reconnect_backoff_s
        t0 = time.monotonic()
        attempt = 0
        while not self._connect_quietly():
            if not self._may_retry(attempt, delay, t0):
                raise PeerUnreachable(
                    f"{self.label}: cannot connect (refused or unreachable) after {attempt + 1} attempts over "
                    f"{time.monotonic() - t0:.2f} s; is the device on and its Modbus TCP server enabled?")
            attempt += 1
            time.sleep(delay)
            delay *= 2

    def _connect_quietly(self) -> bool:
        try:
            return bool(self.client.connect())
        except OSError:
            return False

    def close(self) -> None:
        self.client.close()

    # ------------------------------------------------------------------ requests
    def read(self, address: int, count: int, what: str) -> list[int]:
        rr = self._call(f"read of {what} (registers {address}..{address + count - 1})",
                        lambda: self.client.read_holding_registers(address, count=count, device_id=self.unit_id))
        regs = list(rr.registers)
        if len(regs) != count:
            raise InfrastructureError(f"{self.label}: answered a read of {count} registers at {address} with "
                                      f"{len(regs)} registers (malformed reply)")
        return regs

    def write(self, address: int, values: list[int], what: str) -> None:
        self._call(f"write of {what} (registers {address}..{address + len(values) - 1})",
                   lambda: self.client.write_registers(address, list(values), device_id=self.unit_id))

    def _call(self, what: str, request):
        from pymodbus.constants import ExcCodes
        from pymodbus.exceptions import ConnectionException, ModbusException, ModbusIOException

        delay = self.timing.reconnect_backoff_s
        attempt = 0
        t_fail = 0.0
        while True:
            self._rx = b""
            self.stats["requests"] += 1
            try:
                if not self.client.connected and not self._connect_quietly():
                    raise ConnectionException("connect failed")
                rr = request()
            except (ConnectionException, OSError) as exc:
                # dropped, reset or refused connection: a holding-register read or write is idempotent,
                # so reconnecting and repeating it is safe
                self.client.close()
                if attempt == 0:
                    t_fail = time.monotonic()
                if not self._may_retry(attempt, delay, t_fail):
                    raise PeerUnreachable(
                        f"{self.label}: connection lost during {what}; {attempt} reconnect attempts failed "
                        f"({str(exc).splitlines()[0][:120]})") from None
                attempt += 1
                self.stats["reconnects"] += 1
                time.sleep(delay)
                delay *= 2
                continue
            except ModbusIOException as exc:
                self.client.close()  # drop any late reply still in flight
                msg = str(exc)
                if "transaction id" in msg:
                    raise PeerUnreachable(
                        f"{self.label}: answered {what} with a late reply to an earlier request "
                        f"(peer slower than timeout_s={self.timing.timeout_s} s)") from None
                if self._rx:
                    raise InfrastructureError(
                        f"{self.label}: sent {len(self._rx)} bytes in reply to {what} that are not a valid "
                        f"Modbus/TCP frame: {self._rx[:32].hex(' ')}") from None
                budget = self.timing.timeout_s * (self.timing.retries + 1)
                raise PeerUnreachable(
                    f"{self.label}: no reply to {what} within {budget:.2f} s "
                    f"({self.timing.retries + 1} attempts): peer silent or slower than timeout_s") from None
            except ModbusException as exc:
                self.client.close()
                raise InfrastructureError(f"{self.label}: {what} failed: {exc}") from None
            if rr.isError():
                code = getattr(rr, "exception_code", None)
                try:
                    cname = ExcCodes(code).name if code is not None else "unknown"
                except (ValueError, TypeError):
                    cname = "unknown"
                raise InfrastructureError(f"{self.label}: answered {what} with Modbus exception {code} ({cname})")
            return rr
