"""GigE Vision through Aravis 0.8 (GObject introspection): discovery, the device's choice, GenICam features
checked against the device's own description, and the stream. Imported only when a backend is built."""

from __future__ import annotations

import difflib
import ipaddress
import socket
import struct
import threading
import time
from dataclasses import dataclass
from typing import Any

from pipeline_core.errors import InfrastructureError, Issue, UserInputError

from .params import FeatureValue

#: the recipe field the features come from (issues name it)
FEATURES_FIELD = "cell.line_scanner.params.features"
INSTALL_HINT = ("install the Debian packages gir1.2-aravis-0.8 (aravis-tools for the emulator) and "
                "pip install 'earphone-cell[gige]' (PyGObject); `bash scripts/bootstrap.sh setup` does both")


def load_aravis() -> Any:
    """The ``Aravis`` 0.8 module, or an InfrastructureError saying what to install."""
    try:
        import gi

        gi.require_version("Aravis", "0.8")
        from gi.repository import Aravis
    except (ImportError, ValueError) as exc:
        raise InfrastructureError(f"Aravis 0.8 is not available to Python ({exc}): {INSTALL_HINT}") from None
    return Aravis


def glib_error() -> type[Exception]:
    """gi's ``GLib.Error``: what Aravis raises when a device or a GenICam node refuses (after load_aravis)."""
    from gi.repository import GLib

    return GLib.Error


@dataclass(frozen=True)
class FoundDevice:
    id: str
    serial: str
    address: str
    vendor: str
    model: str
    protocol: str
    #: what Aravis opens it by ("": its ID)
    open_name: str = ""

    def describe(self) -> str:
        return f"{self.id} (serial {self.serial}, {self.address}, {self.vendor} {self.model}, {self.protocol})"

    def matches(self, wanted: str) -> bool:
        w = wanted.strip()
        return w.lower() in (self.id.lower(), self.serial.lower()) or w == self.address


def discover(Aravis: Any) -> list[FoundDevice]:
    """Every device Aravis finds now (GigE Vision discovery on every interface, USB3 Vision)."""
    Aravis.update_device_list()
    out = []
    for i in range(Aravis.get_n_devices()):
        out.append(FoundDevice(Aravis.get_device_id(i) or "", Aravis.get_device_serial_nbr(i) or "",
                               Aravis.get_device_address(i) or "", Aravis.get_device_vendor(i) or "",
                               Aravis.get_device_model(i) or "", Aravis.get_device_protocol(i) or ""))
    return out


def choose_device(Aravis: Any, wanted: str | None, timeout_s: float) -> FoundDevice:
    """The device named by ID, serial or address (or the only one), looking again until ``timeout_s``.
    None found, or not the one wanted: InfrastructureError listing what was found; several found and none
    named: UserInputError (the recipe must say which)."""
    deadline = time.monotonic() + timeout_s
    host = (wanted or "").strip()
    if _is_ipv4(host):  # named by address: asked directly, found as soon as it answers
        while True:
            hit = probe_address(host, min(0.2, max(0.01, deadline - time.monotonic())))
            if hit is not None:
                return hit
            if time.monotonic() >= deadline:
                raise InfrastructureError(f"GigE Vision device {wanted!r} not found within {timeout_s:g} s: nothing "
                                          f"answered discovery at {host}:{GVCP_PORT} (cable, power, the PC's "
                                          "address on the sensor's subnet, a firewall on UDP 3956?)")
    while True:
        found = discover(Aravis)
        hits = [d for d in found if wanted is None or d.matches(wanted)]
        if len(hits) == 1:
            return hits[0]
        if len(hits) > 1 and wanted is None:
            raise UserInputError([Issue("<recipe>", None, None, "cell.line_scanner.params.device",
                                        f"{len(hits)} devices found, name one by ID, serial or address: "
                                        + "; ".join(d.describe() for d in hits))])
        if len(hits) > 1:
            raise UserInputError([Issue("<recipe>", None, None, "cell.line_scanner.params.device",
                                        f"{wanted!r} names {len(hits)} devices: "
                                        + "; ".join(d.describe() for d in hits))])
        if time.monotonic() >= deadline:
            break
        time.sleep(0.2)
    what = f"GigE Vision device {wanted!r}" if wanted else "any GigE Vision device"
    if not found:
        raise InfrastructureError(f"{what} not found within {timeout_s:g} s: no device answered discovery "
                                  "(cable, power, the PC's address on the sensor's subnet, a firewall on UDP 3956?)")
    names = [n for d in found for n in (d.id, d.serial, d.address)]
    close = difflib.get_close_matches(wanted or "", names, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise InfrastructureError(f"{what} not found within {timeout_s:g} s{hint} Found {len(found)}: "
                              + "; ".join(d.describe() for d in found))


#: GigE Vision's control port (GVCP), and where the serial number sits in a discovery ack's bootstrap data
GVCP_PORT = 3956
SERIAL_OFFSET, SERIAL_SIZE = 0xD8, 16


def _ack(host: str, timeout_s: float) -> bytes | None:
    """One GVCP discovery sent to ``host``:3956; the device's discovery ack (header and bootstrap data)."""
    cmd = struct.pack(">BBHHH", 0x42, 0x11, 0x0002, 0, 1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(timeout_s)
        try:
            s.sendto(cmd, (host, GVCP_PORT))
            data, _ = s.recvfrom(1024)
        except OSError:  # timeout, or ICMP port unreachable, or not an IPv4 address
            return None
    if len(data) < 8 + SERIAL_OFFSET + SERIAL_SIZE or struct.unpack(">H", data[2:4])[0] != 0x0003:
        return None
    return data


def _text(data: bytes, offset: int, size: int) -> str:
    return data[8 + offset: 8 + offset + size].split(b"\0", 1)[0].decode("ascii", "replace")


def discover_serial(host: str = "127.0.0.1", timeout_s: float = 0.2) -> str | None:
    """Send one GVCP discovery to ``host``:3956; the serial number of the device that answers, or None."""
    data = _ack(host, timeout_s)
    return None if data is None else _text(data, SERIAL_OFFSET, SERIAL_SIZE)


def probe_address(host: str, timeout_s: float) -> FoundDevice | None:
    """The GigE Vision device at IPv4 address ``host``, asked directly (one unicast discovery, answered in
    milliseconds, where Aravis's discovery pass waits its full second), or None if nothing answers. Its ID
    is Aravis's: manufacturer-model-serial."""
    data = _ack(host, timeout_s)
    if data is None:
        return None
    vendor, model, serial = _text(data, 0x48, 32), _text(data, 0x68, 32), _text(data, SERIAL_OFFSET, SERIAL_SIZE)
    return FoundDevice(f"{vendor}-{model}-{serial}", serial, host, vendor, model, "GigEVision", open_name=host)


def _is_ipv4(text: str) -> bool:
    try:
        ipaddress.IPv4Address(text)
    except ValueError:
        return False
    return True


# ---------------------------------------------------------------------------------------------- features
def feature_names(Aravis: Any, genicam: Any) -> list[str]:
    """Every feature the device's categories list, from ``Root`` down (for "did you mean")."""
    seen: set[str] = set()
    todo = ["Root"]
    while todo and len(seen) < 10000:  # a bound for a malformed description
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        node = genicam.get_node(name)
        if isinstance(node, Aravis.GcCategory):
            todo.extend(node.get_features() or [])
    return sorted(seen - {"Root"})


def _kind(Aravis: Any, node: Any) -> str:
    """GenICam interface of a node: enumeration, boolean, integer, float, string, command or other."""
    for kind, iface in (("enumeration", Aravis.GcEnumeration), ("boolean", Aravis.GcBoolean),
                        ("command", Aravis.GcCommand), ("integer", Aravis.GcInteger), ("float", Aravis.GcFloat),
                        ("string", Aravis.GcString)):
        if isinstance(node, iface):
            return kind
    return "other"


class Features:
    """The GenICam features of one opened device, checked against its own description."""

    def __init__(self, Aravis: Any, device: Any, label: str):
        self.Aravis, self.device, self.label = Aravis, device, label
        self.GError = glib_error()
        self.genicam = device.get_genicam()
        self.names = feature_names(Aravis, self.genicam)

    def node(self, name: str) -> Any:
        return self.genicam.get_node(name)

    def get(self, name: str) -> Any:
        """The feature's current value (Python type after its GenICam type); InfrastructureError if unreadable."""
        node = self.node(name)
        if node is None:
            raise InfrastructureError(f"{self.label}: the device has no feature {name!r}")
        try:
            kind = _kind(self.Aravis, node)
            if kind == "enumeration":
                return node.get_string_value()
            if kind in ("boolean", "integer", "float", "string"):
                return node.get_value()
            return node.get_value_as_string()
        except self.GError as exc:  # the device did not answer
            raise InfrastructureError(f"{self.label}: reading {name} failed: {exc}") from None

    def check_names_and_types(self, features: dict[str, FeatureValue]) -> None:
        """Unknown names and wrong types, all at once (UserInputError naming each), before anything is written."""
        issues = []
        for name, value in features.items():
            field = f"{FEATURES_FIELD}.{name}"
            node = self.node(name)
            if node is None or not isinstance(node, self.Aravis.GcFeatureNode):
                close = difflib.get_close_matches(name, self.names, n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                issues.append(Issue(self.label, None, None, field, f"the device has no feature {name!r}{hint}"))
                continue
            problem = self._type_problem(name, node, value)
            if problem:
                issues.append(Issue(self.label, None, None, field, problem))
        if issues:
            raise UserInputError(issues)

    def _type_problem(self, name: str, node: Any, value: FeatureValue) -> str | None:
        kind = _kind(self.Aravis, node)
        if kind == "enumeration":
            allowed = list(node.dup_available_string_values() or [])
            if not isinstance(value, str):
                return f"{name} is an enumeration ({', '.join(allowed)}), got {value!r}"
            if value not in allowed:
                close = difflib.get_close_matches(value, allowed, n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                return f"{name}: {value!r} is not one of {', '.join(allowed)}{hint}"
            return None
        expected = {"boolean": (bool,), "integer": (int,), "float": (int, float), "string": (str,)}.get(kind)
        if expected is None:
            return f"{name} is a {kind} node, not a setting"
        if not isinstance(value, expected) or (kind != "boolean" and isinstance(value, bool)):
            return f"{name} is a {kind} feature, got {type(value).__name__} {value!r}"
        return None

    def _range_problem(self, name: str, node: Any, value: FeatureValue) -> str | None:
        kind = _kind(self.Aravis, node)
        mode = node.get_actual_access_mode()
        if mode not in (self.Aravis.GcAccessMode.RW, self.Aravis.GcAccessMode.WO) or not node.is_available() \
                or node.is_locked():
            return f"{name} is not writable now (access {mode.value_nick.upper()}, " \
                   f"available {node.is_available()}, locked {node.is_locked()})"
        if kind in ("integer", "float"):
            lo, hi = node.get_min(), node.get_max()
            unit = (node.get_unit() or "") if kind == "float" else ""
            if not lo <= value <= hi:
                return f"{name} = {value!r} is out of range [{lo:g}, {hi:g}]{' ' + unit if unit else ''}"
            if kind == "integer":
                inc = node.get_inc()
                if inc > 1 and (int(value) - lo) % inc:
                    return f"{name} = {value!r} is not min {lo} plus a multiple of the increment {inc}"
        return None

    def apply(self, features: dict[str, FeatureValue]) -> dict[str, Any]:
        """Check each feature's access and range, write it, read it back (in the recipe's order, since one
        feature's range may follow another's value). Returns the read-back values."""
        out: dict[str, Any] = {}
        for name, value in features.items():
            node = self.node(name)
            problem = self._range_problem(name, node, value)
            if problem:
                raise UserInputError([Issue(self.label, None, None, f"{FEATURES_FIELD}.{name}", problem)])
            kind = _kind(self.Aravis, node)
            try:
                if kind == "enumeration":
                    node.set_string_value(value)
                elif kind == "float":
                    node.set_value(float(value))
                else:
                    node.set_value(value)
            except self.GError as exc:  # from the device or the node (names, types and ranges are checked above)
                raise InfrastructureError(f"{self.label}: setting {name} = {value!r} failed: {exc}") from None
            got = self.get(name)
            ok = abs(float(got) - float(value)) <= 1e-6 * max(1.0, abs(float(value))) if kind == "float" \
                else got == value
            if not ok:
                raise UserInputError([Issue(self.label, None, None, f"{FEATURES_FIELD}.{name}",
                                            f"wrote {value!r}, the device reads back {got!r}")])
            out[name] = got
        return out


# ---------------------------------------------------------------------------------------------- release
def release_in_background(box: list[Any]) -> None:
    """Drop Aravis objects of a device that may have stopped answering without blocking the caller:
    finalizing them sends GVCP commands (stop the stream, leave control) that each wait out Aravis's retries
    (seconds). ``box`` must hold the only references (the caller keeps none): a daemon thread empties it,
    so the process may exit before it finishes."""
    threading.Thread(target=box.clear, name="aravis-release", daemon=True).start()
