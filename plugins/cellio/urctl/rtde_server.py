"""RTDE protocol version 2 on TCP 30004, as a UR controller serves it to ur_rtde.

Big-endian; every message is ``uint16 size`` (header included) + ``uint8 type`` + payload. A client
negotiates the protocol version ('V'), reads the controller version ('v'), sets up one output recipe
('O': frequency and variable names, answered with a recipe id and the RTDE type of each name, or
``NOT_FOUND``) and any number of input recipes ('I': answered with the types, ``IN_USE`` when another
connection writes one of the fields), then starts ('S') and pauses ('P') the output stream. Input data
packages ('U': recipe id + fields) write the controller's input registers; an input keeps its last value.
The controller pushes output data packages from its cycle (:meth:`RtdeServer.publish`).
"""

from __future__ import annotations

import contextlib
import socket
import struct
import threading
from typing import Any

from .registers import FORMATS, INPUT_TYPES, OUTPUT_TYPES, unpack_value

PORT = 30004
V_PROTOCOL, V_CONTROL, SETUP_OUT, SETUP_IN, START, PAUSE, DATA, TEXT = 86, 118, 79, 73, 83, 80, 85, 77


def _message(kind: int, payload: bytes) -> bytes:
    return struct.pack(">HB", len(payload) + 3, kind) + payload


class _Client:
    """One RTDE connection: its recipes and whether its output stream runs."""

    def __init__(self, sock: socket.socket, peer: str):
        self.sock = sock
        self.peer = peer
        self.out_names: list[str] = []
        self.out_every = 1  # send every n-th controller cycle (the recipe's frequency)
        self.out_id = 0
        self.out_struct = struct.Struct(">B")
        self.in_recipes: dict[int, list[str]] = {}
        self.started = False
        self.send_lock = threading.Lock()
        self.closed = False

    def send(self, data: bytes) -> bool:
        with self.send_lock:
            if self.closed:
                return False
            try:
                self.sock.sendall(data)
                return True
            except OSError:
                self.closed = True
                return False


class RtdeServer:
    """The controller's RTDE server. ``controller`` supplies ``version`` (4 ints), ``rate_hz``,
    ``write_inputs(fields, client_id)`` and ``outputs()`` (a dict of every output variable's value)."""

    def __init__(self, controller: Any, host: str, port: int = PORT):
        self.ctl = controller
        self.host = host
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind((host, port))
        self.sock.listen(8)
        self.port = self.sock.getsockname()[1]
        self._clients: list[_Client] = []
        self._owners: dict[str, _Client] = {}  # input field -> the connection that set it up
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._cycle = 0
        threading.Thread(target=self._accept, name="rtde-accept", daemon=True).start()

    # ------------------------------------------------------------------ connections
    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                conn, addr = self.sock.accept()
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            client = _Client(conn, f"{addr[0]}:{addr[1]}")
            with self._lock:
                self._clients.append(client)
            threading.Thread(target=self._serve, args=(client,), name="rtde-client", daemon=True).start()

    def _recv_exact(self, client: _Client, n: int) -> bytes | None:
        buf = b""
        while len(buf) < n:
            try:
                part = client.sock.recv(n - len(buf))
            except OSError:
                return None
            if not part:
                return None
            buf += part
        return buf

    def _serve(self, client: _Client) -> None:
        try:
            while not self._stop.is_set():
                head = self._recv_exact(client, 3)
                if head is None:
                    return
                size, kind = struct.unpack(">HB", head)
                payload = self._recv_exact(client, size - 3) if size > 3 else b""
                if payload is None:
                    return
                self._handle(client, kind, payload)
        finally:
            self._drop(client)

    def _drop(self, client: _Client) -> None:
        with self._lock:
            client.closed = True
            if client in self._clients:
                self._clients.remove(client)
            for field in [f for f, c in self._owners.items() if c is client]:
                del self._owners[field]
        with contextlib.suppress(OSError):
            client.sock.close()

    # ------------------------------------------------------------------ messages
    def _handle(self, client: _Client, kind: int, payload: bytes) -> None:
        if kind == V_PROTOCOL:
            (version,) = struct.unpack(">H", payload[:2])
            client.send(_message(V_PROTOCOL, struct.pack(">B", 1 if version in (1, 2) else 0)))
        elif kind == V_CONTROL:
            client.send(_message(V_CONTROL, struct.pack(">IIII", *self.ctl.version)))
        elif kind == SETUP_OUT:
            (freq,) = struct.unpack(">d", payload[:8])
            names = [n for n in payload[8:].decode("ascii", "replace").split(",") if n]
            types = [OUTPUT_TYPES.get(self._version_name(n), "NOT_FOUND") for n in names]
            ok = "NOT_FOUND" not in types and 0 < freq <= self.ctl.rate_hz
            if ok:
                client.out_names = names
                client.out_struct = struct.Struct(">B" + "".join(FORMATS[OUTPUT_TYPES[n]][1:] for n in names))
                client.out_every = max(1, round(self.ctl.rate_hz / freq))
                client.out_id = 1
            client.send(_message(SETUP_OUT, struct.pack(">B", client.out_id if ok else 0)
                                 + ",".join(types).encode()))
        elif kind == SETUP_IN:
            names = [n for n in payload.decode("ascii", "replace").split(",") if n]
            self._setup_inputs(client, names)
        elif kind == START:
            client.started = bool(client.out_names)
            client.send(_message(START, struct.pack(">B", 1 if client.started else 0)))
        elif kind == PAUSE:
            client.started = False
            client.send(_message(PAUSE, struct.pack(">B", 1)))
        elif kind == DATA:
            self._data(client, payload)

    def _version_name(self, name: str) -> str:
        """The name as this controller knows it (``ft_raw_wrench`` exists from 5.9 on, for example)."""
        return name if self.ctl.has_output(name) else ""

    def _setup_inputs(self, client: _Client, names: list[str]) -> None:
        with self._lock:
            types = []
            for n in names:
                owner = self._owners.get(n)
                if n not in INPUT_TYPES:
                    types.append("NOT_FOUND")
                elif owner is not None and owner is not client:
                    types.append("IN_USE")
                else:
                    types.append(INPUT_TYPES[n])
            ok = all(t not in ("NOT_FOUND", "IN_USE") for t in types)
            rid = 0
            if ok:
                rid = len(client.in_recipes) + 1
                if rid > 255:
                    rid, ok = 0, False
            if ok:
                client.in_recipes[rid] = names
                for n in names:
                    self._owners[n] = client
        client.send(_message(SETUP_IN, struct.pack(">B", rid) + ",".join(types).encode()))

    def _data(self, client: _Client, payload: bytes) -> None:
        if not payload:
            return
        names = client.in_recipes.get(payload[0])
        if names is None:
            return
        fields, off = {}, 1
        try:
            for n in names:
                fields[n], off = unpack_value(INPUT_TYPES[n], payload, off)
        except struct.error:
            return  # a short package: a real controller drops it too
        self.ctl.write_inputs(fields, id(client))

    # ------------------------------------------------------------------ output stream
    def publish(self, values: dict[str, Any]) -> None:
        """One controller cycle: a data package to every started client whose rate falls on this cycle."""
        self._cycle += 1
        with self._lock:
            clients = [c for c in self._clients if c.started and self._cycle % c.out_every == 0]
        for c in clients:
            flat: list[Any] = [c.out_id]
            for n in c.out_names:
                v = values[n]
                if isinstance(v, (list, tuple)):
                    flat.extend(v)
                else:
                    flat.append(v)
            if not c.send(_message(DATA, c.out_struct.pack(*flat))):
                self._drop(c)

    def drop_all(self) -> None:
        """Close every connection (the controller went away)."""
        with self._lock:
            clients = list(self._clients)
        for c in clients:
            with c.send_lock:
                c.closed = True
            with contextlib.suppress(OSError):
                c.sock.shutdown(socket.SHUT_RDWR)
            self._drop(c)

    def close(self) -> None:
        self._stop.set()
        with contextlib.suppress(OSError):
            self.sock.close()
        self.drop_all()
