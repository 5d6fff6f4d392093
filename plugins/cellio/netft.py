"""ATI Net F/T client: RDT over UDP, counts per unit from the box's netftapi2.xml or the recipe."""

from __future__ import annotations

import socket
import threading
import time
import urllib.error
import urllib.request
import xml.etree.ElementTree as ET

import numpy as np

from pipeline_core.errors import InfrastructureError
from pipeline_core.interfaces import ForceTorqueSensor, WrenchSample

from . import rdt
from .params import NetFtParams

MAX_XML_BYTES = 1 << 20
REORDER_WINDOW = 64  # a record this many behind is late; further behind, the sequence restarted


def read_counts_per_unit(url: str, timeout_s: float) -> tuple[float, float]:
    """(cfgcpf, cfgcpt) from a Net F/T ``netftapi2.xml``."""
    try:
        with urllib.request.urlopen(url, timeout=timeout_s) as resp:  # noqa: S310 - the configured box
            body = resp.read(MAX_XML_BYTES)
    except (urllib.error.URLError, OSError) as exc:
        raise InfrastructureError(f"Net F/T configuration {url}: cannot fetch ({exc}); give counts_per_force "
                                  f"and counts_per_torque in the recipe or check the box address") from None
    try:
        root = ET.fromstring(body)
    except ET.ParseError as exc:
        raise InfrastructureError(f"Net F/T configuration {url}: not valid XML ({exc})") from None
    out = []
    for tag in ("cfgcpf", "cfgcpt"):
        node = root.find(f".//{tag}")
        if node is None or not (node.text or "").strip():
            raise InfrastructureError(f"Net F/T configuration {url}: element <{tag}> is missing")
        try:
            value = float(node.text)
        except ValueError:
            value = float("nan")
        if not np.isfinite(value) or value <= 0:
            raise InfrastructureError(f"Net F/T configuration {url}: <{tag}> is {node.text!r}, "
                                      f"expected a positive number of counts per unit")
        out.append(value)
    return out[0], out[1]


class NetFtSensor(ForceTorqueSensor):
    """Streams RDT records in a receiver thread; :meth:`read` returns the newest one.

    Loss is counted by ``rdt_sequence``; older or duplicate records (reordering) are dropped; a
    sequence far behind the last one is a restarted box and resynchronises. While the stream is
    stale the start request is re-sent with backoff.
    A stream older than ``stale_timeout_s``, an unreachable port or a loss rate above
    ``max_loss_fraction`` raises InfrastructureError naming the box.
    """

    def __init__(self, params: NetFtParams):
        self.p = params
        self.label = f"Net F/T at {params.host}:{params.port}"
        if params.counts_per_force is not None and params.counts_per_torque is not None:
            self.counts_per_force, self.counts_per_torque = params.counts_per_force, params.counts_per_torque
        else:
            url = params.config_url or f"http://{params.host}/netftapi2.xml"
            cpf, cpt = read_counts_per_unit(url, params.http_timeout_s)
            self.counts_per_force = params.counts_per_force or cpf
            self.counts_per_torque = params.counts_per_torque or cpt
        self._scale = np.array([self.counts_per_force] * 3 + [self.counts_per_torque] * 3)
        self._lock = threading.Lock()
        self._latest: tuple[int, int, int, np.ndarray, float] | None = None
        self._fault: InfrastructureError | None = None
        self._stop = threading.Event()
        self.lost = 0
        self.out_of_order = 0
        self.malformed = 0
        self.received = 0
        self.restarts = 0
        self.resyncs = 0
        self._next_restart = 0.0
        self._restart_backoff_s = 0.05
        self._win_expected = 0
        self._win_lost = 0
        self._last_seq: int | None = None
        self._t0 = time.monotonic()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.connect((params.host, params.port))
            self.sock.settimeout(0.02)
        except OSError as exc:
            self.sock.close()
            raise InfrastructureError(f"{self.label}: cannot open the RDT socket ({exc})") from None
        self._thread = threading.Thread(target=self._rx_loop, name="netft-rdt", daemon=True)
        self._thread.start()
        self._send(rdt.CMD_START_REALTIME, repeats=params.start_repeats)
        self._wait_first()
        if params.bias_on_start:
            self.bias()

    # ------------------------------------------------------------------ protocol
    def _send(self, command: int, repeats: int = 1) -> None:
        for i in range(repeats):
            try:
                self.sock.send(rdt.request(command))
            except OSError as exc:
                raise InfrastructureError(f"{self.label}: cannot send RDT command 0x{command:04x} ({exc})") from None
            if i + 1 < repeats:
                time.sleep(0.002)

    def _wait_first(self) -> None:
        deadline = time.monotonic() + self.p.start_timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if self._latest is not None or self._fault is not None:
                    break
            time.sleep(0.002)
        with self._lock:
            fault, latest = self._fault, self._latest
        if fault is not None or latest is None:
            self.close()
            raise fault or InfrastructureError(
                f"{self.label}: no RDT record within {self.p.start_timeout_s} s of the start command "
                f"(is the box at this address, or is another client streaming?)")

    def _restart_if_stale(self) -> None:
        """Re-send the start request while the stream is stale (lost request, rebooted box): safe,
        it is idempotent. read() still raises meanwhile, so nothing uses the gap as data."""
        now = time.monotonic()
        with self._lock:
            latest = self._latest
        if latest is None or now - latest[4] <= self.p.stale_timeout_s or now < self._next_restart:
            return
        try:
            self.sock.send(rdt.request(rdt.CMD_START_REALTIME))
        except OSError:
            pass
        self.restarts += 1
        self._next_restart = now + self._restart_backoff_s
        self._restart_backoff_s = min(2 * self._restart_backoff_s, 1.0)

    def _rx_loop(self) -> None:
        size = rdt.RECORD.size
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                self._restart_if_stale()
                continue
            except ConnectionRefusedError:
                self._set_fault(f"{self.label}: port unreachable (ICMP): nothing answers RDT requests there")
                continue
            except OSError:
                if self._stop.is_set():
                    return
                continue
            t_rx = time.monotonic()
            if not data or len(data) % size:
                self.malformed += 1
                continue
            for off in range(0, len(data), size):
                self._take(rdt.RECORD.unpack_from(data, off), t_rx)

    def _take(self, rec: tuple, t_rx: float) -> None:
        seq, ft_seq, status = rec[0], rec[1], rec[2]
        if self._last_seq is not None:
            d = rdt.seq_delta(seq, self._last_seq)
            if -REORDER_WINDOW < d <= 0:
                self.out_of_order += 1
                return
            if d <= 0:  # far behind: the box restarted its sequence (reboot, new stream)
                self.resyncs += 1
                d = 1
            self.lost += d - 1
            self._win_expected += d
            self._win_lost += d - 1
        self._last_seq = seq
        self.received += 1
        self._restart_backoff_s = 0.05
        with self._lock:
            self._latest = (seq, ft_seq, status, np.array(rec[3:], dtype=float), t_rx)
        if self._win_expected >= self.p.loss_window:
            frac = self._win_lost / self._win_expected
            if frac > self.p.max_loss_fraction:
                self._set_fault(f"{self.label}: lost {self._win_lost} of {self._win_expected} RDT records "
                                f"({frac:.1%}, limit {self.p.max_loss_fraction:.1%}): the UDP link is unusable")
            self._win_expected = self._win_lost = 0

    def _set_fault(self, msg: str) -> None:
        with self._lock:
            if self._fault is None:
                self._fault = InfrastructureError(msg)

    # ------------------------------------------------------------------ ForceTorqueSensor
    def read(self) -> WrenchSample:
        with self._lock:
            fault, latest = self._fault, self._latest
        if fault is not None:
            raise fault
        if latest is None:
            raise InfrastructureError(f"{self.label}: no RDT record received")
        seq, _ft_seq, status, counts, t_rx = latest
        age = time.monotonic() - t_rx
        if age > self.p.stale_timeout_s:
            raise InfrastructureError(f"{self.label}: newest RDT record (sequence {seq}) is {age * 1000:.0f} ms old, "
                                      f"limit {self.p.stale_timeout_s * 1000:.0f} ms: the stream stopped")
        wrench = counts / self._scale
        overload = bool(np.any(np.abs(wrench) >= np.asarray(self.overload_range)))
        return WrenchSample(seq=seq, t_s=t_rx - self._t0, wrench=wrench, status=int(status), overload=overload)

    def bias(self) -> None:
        """The box's software bias (command 0x0042): it tares on its side."""
        self._send(rdt.CMD_SET_SOFTWARE_BIAS, repeats=2)

    def close(self) -> None:
        if self._stop.is_set():
            return
        try:
            self.sock.send(rdt.request(rdt.CMD_STOP))
        except OSError:
            pass
        self._stop.set()
        self._thread.join(1.0)
        self.sock.close()
