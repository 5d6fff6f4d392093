"""An ATI Net F/T box's configuration over HTTP: ``netftapi2.xml`` read and checked, the RDT rate and the
filter set through its CGI pages, units converted to N and N·m, sensor models and their ratings.

Fields used (as the box publishes them): ``cfgcpf`` / ``cfgcpt`` counts per force / torque unit;
``scfgfu`` / ``scfgtu`` the unit names (``cfgfu`` / ``cfgtu`` their codes: force 1 lbf, 2 N, 3 klbf, 4 kN,
5 kgf, 6 gf; torque 1 lbf-in, 2 lbf-ft, 3 N-m, 4 N-mm, 5 kgf-cm, 6 kN-m); ``cfgtfx`` the tool transform
(dx;dy;dz;rx;ry;rz in ``scfgtdu`` / ``scfgtau``); ``cfgmr`` the calibration's rating per axis (box units);
``comrdtrate`` the RDT output rate (Hz); ``setuserfilter`` the low-pass filter setting (0 = none);
``runstat`` the status word. ``comm.cgi?comrdtrate=N`` and ``setting.cgi?setuserfilter=N`` change them.

Every request to the box (connect, request, status line, headers and body) ends within its ``timeout_s``
as a whole: a box, or something in its place, that drips its answer is given up at that deadline. Counts
per force and torque outside ``COUNTS_PER_UNIT_RANGE`` are refused.
"""

from __future__ import annotations

import contextlib
import http.client
import math
import socket
import time
import urllib.parse
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline_core.errors import InfrastructureError, UserInputError
from pipeline_core.netio import deadline_file

MAX_XML_BYTES = 1 << 20
#: plausible counts per force / torque unit (cfgcpf, cfgcpt). ATI's boxes publish a whole number of
#: counts (a 32-bit unsigned integer in the calibration record; 1000000 in the manuals' examples) and
#: stream each axis as a 32-bit signed count: above 1e9 counts per unit the stream could not carry even
#: ±2.1 units, so every real load would saturate or read as nearly 0; below 1 count per unit one count
#: would be more than a whole unit (N, lbf, N·m) of resolution. The emulator's CLI takes the same range.
COUNTS_PER_UNIT_RANGE = (1.0, 1e9)
LBF_N = 4.4482216152605
KGF_N = 9.80665
INCH_M = 0.0254
#: force unit name -> newtons per unit (names as the box writes them; case and "-" ignored)
FORCE_UNITS: dict[str, float] = {"n": 1.0, "lbf": LBF_N, "klbf": 1000 * LBF_N, "kn": 1000.0, "kgf": KGF_N,
                                 "gf": KGF_N / 1000}
#: torque unit name -> newton-metres per unit
TORQUE_UNITS: dict[str, float] = {"nm": 1.0, "nmm": 1e-3, "lbfin": LBF_N * INCH_M, "lbfft": LBF_N * 12 * INCH_M,
                                  "kgfcm": KGF_N / 100, "knm": 1000.0}
FORCE_CODES = {1: "lbf", 2: "N", 3: "klbf", 4: "kN", 5: "kgf", 6: "gf"}
TORQUE_CODES = {1: "lbf-in", 2: "lbf-ft", 3: "N-m", 4: "N-mm", 5: "kgf-cm", 6: "kN-m"}
DISTANCE_MM = {"mm": 1.0, "m": 1000.0, "cm": 10.0, "in": 25.4, "inch": 25.4, "ft": 304.8}
ANGLE_DEG = {"degrees": 1.0, "deg": 1.0, "degree": 1.0, "radians": 180 / math.pi, "rad": 180 / math.pi}


def _key(unit: str) -> str:
    return unit.strip().lower().replace("-", "").replace("·", "").replace(" ", "").replace("_", "")


def _scale(unit: str, where: str, table: dict[str, float], codes: dict[int, str], what: str) -> float:
    k = table.get(_key(unit))
    if k is None:
        raise UserInputError(f"{where}: {what} unit {unit!r} cannot be converted to "
                             f"{'N' if table is FORCE_UNITS else 'N·m'} (known: {', '.join(codes.values())})")
    return k


def force_scale(unit: str, where: str) -> float:
    """Newtons per ``unit``; UserInputError naming ``where`` for a unit that cannot be converted."""
    return _scale(unit, where, FORCE_UNITS, FORCE_CODES, "force")


def torque_scale(unit: str, where: str) -> float:
    """Newton-metres per ``unit``; UserInputError naming ``where`` otherwise."""
    return _scale(unit, where, TORQUE_UNITS, TORQUE_CODES, "torque")


@dataclass
class BoxConfig:
    """What the box says about itself (units as it writes them, values converted where named)."""

    url: str
    counts_per_force: float
    counts_per_torque: float
    force_unit: str
    torque_unit: str
    n_per_unit: float
    nm_per_unit: float
    tool_transform_mm_deg: tuple[float, ...] = (0.0,) * 6
    rdt_rate_hz: int | None = None
    user_filter: int | None = None
    rating: tuple[float, ...] | None = None  # cfgmr in N and N·m
    status: int | None = None
    raw: dict[str, str] = field(default_factory=dict)

    @property
    def scale(self) -> np.ndarray:
        """Counts -> N, N·m per axis."""
        return np.array([self.n_per_unit / self.counts_per_force] * 3 + [self.nm_per_unit / self.counts_per_torque] * 3)

    def summary(self) -> dict:
        return {"url": self.url, "counts_per_force": self.counts_per_force, "counts_per_torque": self.counts_per_torque,
                "force_unit": self.force_unit, "torque_unit": self.torque_unit,
                "tool_transform_mm_deg": list(self.tool_transform_mm_deg), "rdt_rate_hz": self.rdt_rate_hz,
                "user_filter": self.user_filter, "rating_n_nm": None if self.rating is None else list(self.rating)}


class _DeadlineSocket:
    """The socket an ``http.client`` connection talks through, every send and read ending by ``deadline``."""

    def __init__(self, sock: socket.socket, deadline: float):
        self._sock, self.deadline = sock, deadline

    def sendall(self, data: Any) -> None:
        self._sock.settimeout(max(1e-3, self.deadline - time.monotonic()))
        self._sock.sendall(data)

    def makefile(self, mode: str, *args: Any, **kwargs: Any) -> Any:
        return deadline_file(self._sock, self.deadline)

    def close(self) -> None:
        pass  # http.client closes its connection before the body is read; fetch() closes the socket after


class _Connection(http.client.HTTPConnection):
    def __init__(self, host: str, port: int | None, deadline: float):
        super().__init__(host, port, timeout=max(1e-3, deadline - time.monotonic()))
        self.deadline = deadline
        self.raw: socket.socket | None = None

    def connect(self) -> None:
        super().connect()
        self.raw = self.sock
        self.sock = _DeadlineSocket(self.raw, self.deadline)


def fetch(url: str, timeout_s: float) -> bytes:
    """The body of ``GET url`` (http only), all of it within ``timeout_s``; InfrastructureError otherwise."""
    parts = urllib.parse.urlsplit(url)
    if parts.scheme != "http" or not parts.hostname:
        raise UserInputError(f"Net F/T configuration {url}: expected an http:// address of the box")
    hint = "give counts_per_force and counts_per_torque in the recipe or check the box address"
    conn = _Connection(parts.hostname, parts.port, time.monotonic() + timeout_s)
    try:
        path = parts.path or "/"
        conn.request("GET", f"{path}?{parts.query}" if parts.query else path, headers={"Connection": "close"})
        resp = conn.getresponse()
        body = resp.read(MAX_XML_BYTES + 1)
        status, reason = resp.status, resp.reason
    except TimeoutError:
        raise InfrastructureError(f"Net F/T configuration {url}: no complete answer within {timeout_s:g} s "
                                  f"(connect, headers and body); {hint}") from None
    except (OSError, http.client.HTTPException) as exc:
        raise InfrastructureError(f"Net F/T configuration {url}: cannot fetch ({exc or type(exc).__name__}); "
                                  f"{hint}") from None
    finally:
        conn.close()
        if conn.raw is not None:
            conn.raw.close()
    if status != 200:
        raise InfrastructureError(f"Net F/T configuration {url}: the box answered HTTP {status} {reason}; {hint}")
    if len(body) > MAX_XML_BYTES:
        raise InfrastructureError(f"Net F/T configuration {url}: more than {MAX_XML_BYTES} bytes, not a "
                                  f"netftapi2.xml")
    return body


def _numbers(text: str, n: int, url: str, tag: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.replace(",", ";").split(";") if v.strip())
    except ValueError:
        vals = ()
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise InfrastructureError(f"Net F/T configuration {url}: <{tag}> is {text!r}, expected {n} numbers")
    return vals


def parse_config(body: bytes, url: str) -> BoxConfig:
    """BoxConfig from a netftapi2.xml body; InfrastructureError for a broken file, UserInputError for units
    the project cannot convert."""
    try:
        root = ET.fromstring(body)
    except ET.ParseError as exc:
        raise InfrastructureError(f"Net F/T configuration {url}: not valid XML ({exc})") from None
    raw = {el.tag.rsplit("}", 1)[-1].lower(): (el.text or "").strip() for el in root.iter()}
    counts = []
    for tag in ("cfgcpf", "cfgcpt"):
        if not raw.get(tag):
            raise InfrastructureError(f"Net F/T configuration {url}: element <{tag}> is missing")
        try:
            value = float(raw[tag])
        except ValueError:
            value = float("nan")
        lo, hi = COUNTS_PER_UNIT_RANGE
        if not lo <= value <= hi:  # NaN fails too
            raise InfrastructureError(f"Net F/T configuration {url}: <{tag}> is {raw[tag]!r}, expected counts "
                                      f"per unit from {lo:g} to {hi:g} (the box's calibration is wrong or this "
                                      f"is not a Net F/T box)")
        counts.append(value)
    fu = _unit(raw, "scfgfu", "cfgfu", FORCE_CODES, url, "force")
    tu = _unit(raw, "scfgtu", "cfgtu", TORQUE_CODES, url, "torque")
    kf, kt = force_scale(fu, f"Net F/T configuration {url}"), torque_scale(tu, f"Net F/T configuration {url}")
    cfg = BoxConfig(url, counts[0], counts[1], fu, tu, kf, kt, raw=raw)
    if raw.get("cfgtfx"):
        t = _numbers(raw["cfgtfx"], 6, url, "cfgtfx")
        dist = DISTANCE_MM.get(raw.get("scfgtdu", "mm").strip().lower())
        ang = ANGLE_DEG.get(raw.get("scfgtau", "degrees").strip().lower())
        if dist is None or ang is None:
            raise UserInputError(f"Net F/T configuration {url}: tool transform units {raw.get('scfgtdu')!r} / "
                                 f"{raw.get('scfgtau')!r} cannot be converted to mm / degrees")
        cfg.tool_transform_mm_deg = tuple(v * dist for v in t[:3]) + tuple(v * ang for v in t[3:])
    for tag, attr in (("comrdtrate", "rdt_rate_hz"), ("setuserfilter", "user_filter")):
        if raw.get(tag, "").lstrip("-").isdigit():
            setattr(cfg, attr, int(raw[tag]))
    if raw.get("cfgmr"):
        mr = _numbers(raw["cfgmr"], 6, url, "cfgmr")
        cfg.rating = tuple(v * kf for v in mr[:3]) + tuple(v * kt for v in mr[3:])
    if raw.get("runstat"):
        with contextlib.suppress(ValueError):
            cfg.status = int(raw["runstat"], 0)
    return cfg


def _unit(raw: dict[str, str], name_tag: str, code_tag: str, codes: dict[int, str], url: str, what: str) -> str:
    if raw.get(name_tag):
        return raw[name_tag]
    code = raw.get(code_tag, "")
    if code.isdigit() and int(code) in codes:
        return codes[int(code)]
    if code:
        raise UserInputError(f"Net F/T configuration {url}: <{code_tag}> {what} unit code {code!r} is not one of "
                             f"{sorted(codes)} ({', '.join(codes.values())})")
    raise InfrastructureError(f"Net F/T configuration {url}: neither <{name_tag}> nor <{code_tag}> gives the "
                              f"{what} unit")


def read_config(url: str, timeout_s: float) -> BoxConfig:
    return parse_config(fetch(url, timeout_s), url)


def cgi_url(xml_url: str, page: str, **query: int) -> str:
    parts = urllib.parse.urlsplit(xml_url)
    return urllib.parse.urlunsplit((parts.scheme, parts.netloc, f"/{page}", urllib.parse.urlencode(query), ""))


def apply_settings(cfg: BoxConfig, rdt_rate_hz: int | None, user_filter: int | None, timeout_s: float) -> BoxConfig:
    """Set the RDT rate and the filter where the recipe asks and the box differs; re-read and verify."""
    changes = [(page, key, want) for page, key, want, have in
               (("comm.cgi", "comrdtrate", rdt_rate_hz, cfg.rdt_rate_hz),
                ("setting.cgi", "setuserfilter", user_filter, cfg.user_filter)) if want is not None and want != have]
    if not changes:
        return cfg
    for page, key, want in changes:
        fetch(cgi_url(cfg.url, page, **{key: want}), timeout_s)
    new = read_config(cfg.url, timeout_s)
    for _page, key, want in changes:
        got = new.rdt_rate_hz if key == "comrdtrate" else new.user_filter
        if got != want:
            raise InfrastructureError(f"Net F/T configuration {cfg.url}: set {key}={want} but the box reports "
                                      f"{got}: outside its allowed values?")
    return new
