"""Scene and model files checked against their own headers before and after Open3D reads them.

Open3D keeps whatever it manages to read of a torn file (a PLY cut short loads its first points,
an ASCII one fills the rest with garbage) and only prints a warning, so every reader here checks:

* the file is a regular file within limit scene_bytes;
* PLY: the header parses, the declared counts are within scene_points / mesh_triangles, and the
  body holds what the header declares (binary: the bytes; ASCII: the lines); after the read,
  Open3D returned as many vertices (and faces) as declared;
* PCD: ``POINTS`` = ``WIDTH`` × ``HEIGHT`` within the limit, and the body holds them;
* XYZ (``.xyz .xyzn .xyzrgb .pts``): parsed here, every line three numbers or more;
* STL: binary size = 84 + 50 × triangles, ASCII facets closed and ``endsolid`` at the end;
  OFF: the header counts and the lines;
* every coordinate finite (scenes may mark "no data" with NaN) and within limit coord_abs,
  every face index within the vertices.

Every refusal is a UserInputError naming the file and, for a limit, the limit (exit 2).
"""

from __future__ import annotations

import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline_core.errors import Issue, UserInputError
from pipeline_core.limits import check_regular, limit, refuse

from .mesh import TriMesh

PLY_TYPES = {"char": 1, "int8": 1, "uchar": 1, "uint8": 1, "short": 2, "int16": 2, "ushort": 2, "uint16": 2,
             "int": 4, "int32": 4, "uint": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8}
HEADER_MAX = 64 << 10
XYZ_EXT = {".xyz", ".xyzn", ".xyzrgb", ".pts"}


def bad(path, msg: str, field: str = "") -> UserInputError:
    return UserInputError([Issue(str(path), None, None, field, msg)])


def _lines_after(path: Path, offset: int) -> tuple[int, bool]:
    """(non-empty lines after byte ``offset``, whether the last one ends with a newline)."""
    n, last, pending = 0, b"\n", False
    with open(path, "rb") as fh:
        fh.seek(offset)
        while chunk := fh.read(1 << 20):
            for line in chunk.splitlines(keepends=True):
                if pending:
                    pending = not line.endswith(b"\n")
                    continue
                if line.strip():
                    n += 1
                    pending = not line.endswith(b"\n")
            last = chunk[-1:]
    return n, last == b"\n"


def _header(path: Path, end: bytes) -> tuple[list[str], int]:
    with open(path, "rb") as fh:
        head = fh.read(HEADER_MAX)
    i = head.find(end)
    if i < 0:
        raise bad(path, f"no {end.decode().strip()!r} in the first {HEADER_MAX} bytes: not a valid header")
    stop = head.index(b"\n", i) + 1 if b"\n" in head[i:] else len(head)
    return head[:stop].decode("ascii", errors="replace").splitlines(), stop


def _count(path, value: str, what: str) -> int:
    try:
        n = int(value)
    except ValueError:
        raise bad(path, f"header: {what} {value!r} is not a count") from None
    if n < 0:
        raise bad(path, f"header: {what} {n} is negative")
    return n


@dataclass
class _Element:
    name: str
    count: int
    rowsize: int = 0  # bytes of one row (a list property: its count and three items, at least)
    has_list: bool = False


def check_ply(path: Path) -> dict[str, int]:
    """Counts per element of a PLY whose body holds what its header declares."""
    lines, body_at = _header(path, b"end_header")
    if not lines or lines[0].strip() != "ply":
        raise bad(path, "not a PLY file (first line is not 'ply')")
    fmt: str | None = None
    elements: list[_Element] = []
    current: _Element | None = None
    for raw in lines[1:]:
        words = raw.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3:
            current = _Element(words[1], _count(path, words[2], f"element {words[1]}"))
            elements.append(current)
        elif words[0] == "property" and current is not None:
            if len(words) == 5 and words[1] == "list" and words[2] in PLY_TYPES and words[3] in PLY_TYPES:
                current.rowsize += PLY_TYPES[words[2]] + 3 * PLY_TYPES[words[3]]  # at least a triangle
                current.has_list = True
            elif len(words) == 3 and words[1] in PLY_TYPES:
                current.rowsize += PLY_TYPES[words[1]]
            else:
                raise bad(path, f"header: cannot read {raw.strip()[:80]!r}")
        elif words[0] != "end_header":
            raise bad(path, f"header: cannot read {raw.strip()[:80]!r}")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise bad(path, f"header: unknown format {fmt!r}")
    counts = {e.name: e.count for e in elements}
    _check_counts(path, counts.get("vertex", 0), counts.get("face", 0))
    size = os.path.getsize(path) - body_at
    if fmt == "ascii":
        want = sum(counts.values())
        got, complete = _lines_after(path, body_at)
        if got < want or (got == want and not complete and want):
            raise bad(path, f"torn file: the header declares {want} rows "
                            f"({', '.join(f'{n} {k}' for k, n in counts.items())}), the body holds {got}"
                            + ("" if complete else ", the last one cut short"))
    else:
        need = sum(e.count * e.rowsize for e in elements)
        exact = not any(e.has_list for e in elements)
        if size < need:
            raise bad(path, f"torn file: the header declares {', '.join(f'{n} {k}' for k, n in counts.items())} "
                            f"({'' if exact else 'at least '}{need} bytes), the body holds {size}")
    return counts


def check_pcd(path: Path) -> int:
    lines, body_at = _header(path, b"DATA")
    fields = {}
    for raw in lines:
        words = raw.split()
        if words and not words[0].startswith("#"):
            fields[words[0].upper()] = words[1:]
    try:
        sizes = [int(s) for s in fields["SIZE"]]
        counts = [int(c) for c in fields.get("COUNT", ["1"] * len(sizes))]
        width, height = int(fields["WIDTH"][0]), int(fields.get("HEIGHT", ["1"])[0])
        points = int(fields.get("POINTS", [width * height])[0])
        data = fields["DATA"][0].lower()
    except (KeyError, ValueError, IndexError):
        raise bad(path, "PCD header lacks SIZE, WIDTH or DATA, or holds a non-number") from None
    if points != width * height or points < 0:
        raise bad(path, f"PCD header: POINTS {points} is not WIDTH x HEIGHT = {width} x {height}")
    _check_counts(path, points, 0)
    rowsize = sum(s * c for s, c in zip(sizes, counts))
    size = os.path.getsize(path) - body_at
    if data == "ascii":
        got, complete = _lines_after(path, body_at)
        if got < points or (got == points and points and not complete):
            raise bad(path, f"torn file: the header declares {points} points, the body holds {got} lines")
    elif data == "binary":
        if size < points * rowsize:
            raise bad(path, f"torn file: the header declares {points} points ({points * rowsize} bytes), "
                            f"the body holds {size}")
    elif data == "binary_compressed":
        with open(path, "rb") as fh:
            fh.seek(body_at)
            sizes_raw = fh.read(8)
        if len(sizes_raw) < 8:
            raise bad(path, "torn file: no compressed block after the header")
        compressed, uncompressed = np.frombuffer(sizes_raw, "<u4")
        if uncompressed != points * rowsize or size < 8 + int(compressed):
            raise bad(path, f"torn file: the header declares {points} points ({points * rowsize} bytes), the "
                            f"compressed block declares {uncompressed} and holds {size - 8} of {compressed} bytes")
    else:
        raise bad(path, f"PCD header: unknown DATA {data!r}")
    return points


def read_xyz(path: Path) -> np.ndarray:
    """x y z (first three columns) of an XYZ-family file; ``.pts`` may start with a point count."""
    skip, declared = 0, None
    with open(path, "rb") as fh:
        first = fh.readline(4096).split()
    if path.suffix.lower() == ".pts" and len(first) == 1 and re.fullmatch(rb"\d+", first[0]):
        skip, declared = 1, int(first[0])
    cap = limit("scene_points")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # an empty file: reported by the caller
            pts = np.loadtxt(path, usecols=(0, 1, 2), skiprows=skip, max_rows=cap + 1, comments="#", ndmin=2,
                             dtype=float)
    except ValueError as exc:
        msg = str(exc)
        m = re.search(r"at row (\d+)", msg)
        line = _data_line(path, skip, int(m.group(1))) if m else None
        msg = re.sub(r" at row \d+", "", msg).rstrip(".")
        raise UserInputError([Issue(str(path), line, 1 if line else None, "",
                                    f"not x y z numbers (three or more per line): {msg[:200]}")]) from None
    if len(pts) > cap:
        raise refuse(str(path), "scene_points", f"more than {cap} points")
    if declared is not None and declared != len(pts):
        raise bad(path, f"torn file: the first line declares {declared} points, the file holds {len(pts)}")
    return pts


def _data_line(path: Path, skip: int, row: int) -> int | None:
    """File line (1-based) of data row ``row`` (0-based, as numpy counts: comments and blanks skipped)."""
    with open(path, "rb") as fh:
        for n, raw in enumerate(fh, start=1):
            if n <= skip or not raw.split(b"#")[0].strip():
                continue
            if row == 0:
                return n
            row -= 1
    return None


def check_stl(path: Path) -> int | None:
    """Triangles a binary STL declares (None for ASCII, checked for closed facets)."""
    size = os.path.getsize(path)
    with open(path, "rb") as fh:
        head = fh.read(84)
    n = int(np.frombuffer(head[80:84], "<u4")[0]) if len(head) == 84 else -1
    if n >= 0 and size == 84 + 50 * n:
        _check_counts(path, 0, n)
        return n
    if head[:5].lower() == b"solid":
        with open(path, "rb") as fh:
            text = fh.read()
        opened, closed = text.count(b"facet normal"), text.count(b"endfacet")
        tail = text.rstrip().rsplit(b"\n", 1)[-1].strip().lower()
        if opened != closed or not tail.startswith(b"endsolid"):
            raise bad(path, f"torn ASCII STL: {opened} facets opened, {closed} closed, "
                            f"{'ends' if tail.startswith(b'endsolid') else 'no endsolid at the end'}")
        _check_counts(path, 0, closed)
        return None
    raise bad(path, f"torn binary STL: the header declares {n} triangles ({84 + 50 * n} bytes), the file holds {size}")


def check_off(path: Path) -> None:
    with open(path, "rb") as fh:
        words: list[bytes] = []
        while len(words) < 4:
            line = fh.readline(4096)
            if not line:
                break
            line = line.split(b"#")[0]
            words += line.split()
    if not words or not words[0].endswith(b"OFF") or len(words) < 3:
        raise bad(path, "not an OFF file (no 'OFF' and counts at the top)")
    rest = words[1:] if words[0] == b"OFF" else [words[0][:-3]] + words[1:]
    nv, nf = (_count(path, w.decode(errors="replace"), "count") for w in rest[:2])
    _check_counts(path, nv, nf)
    got, _ = _lines_after(path, 0)
    if got < 2 + nv + nf:
        raise bad(path, f"torn file: the header declares {nv} vertices and {nf} faces, the file holds {got} lines")


def _check_counts(path, points: int, faces: int) -> None:
    if points > limit("scene_points"):
        raise refuse(str(path), "scene_points", f"the header declares {points} points")
    if faces > limit("mesh_triangles"):
        raise refuse(str(path), "mesh_triangles", f"the header declares {faces} faces")


def precheck(path: Path, mesh: bool) -> dict[str, int]:
    """Checks before Open3D reads ``path``; the declared counts to compare afterwards."""
    check_regular(path, "scene_bytes", what="scene" if not mesh else "model")
    ext = path.suffix.lower()
    if ext == ".ply":
        return check_ply(path)
    if ext == ".pcd":
        return {"vertex": check_pcd(path)}
    if ext == ".stl":
        n = check_stl(path)
        return {} if n is None else {"face": n}
    if ext == ".off":
        check_off(path)
    return {}


def check_points(path, pts: np.ndarray, declared: dict[str, int], *, allow_nan: bool) -> np.ndarray:
    """Post-read: as many points as declared, finite (NaN allowed as "no data" in scenes), plausible."""
    pts = np.asarray(pts, dtype=float).reshape(-1, 3)
    if "vertex" in declared and len(pts) != declared["vertex"]:
        raise bad(path, f"torn or unreadable: the header declares {declared['vertex']} points, "
                        f"{len(pts)} could be read")
    finite = np.isfinite(pts)
    if not allow_nan and not finite.all():
        raise bad(path, f"{int((~finite.all(axis=1)).sum())} vertices have a non-finite coordinate")
    if np.isinf(pts).any():
        raise bad(path, "a coordinate is infinite")
    cap = limit("coord_abs")
    big = np.abs(np.where(finite, pts, 0.0)).max() if len(pts) else 0.0
    if big > cap:
        raise refuse(str(path), "coord_abs", f"a coordinate is {big:.4g} (in the file's units)")
    return pts


def check_faces(path, faces: np.ndarray, n_vertices: int, declared: dict[str, int]) -> None:
    if "face" in declared and len(faces) < declared["face"]:  # quads become two triangles: more is fine
        raise bad(path, f"torn or unreadable: the header declares {declared['face']} faces, "
                        f"{len(faces)} triangles could be read")
    if len(faces) and (faces.min() < 0 or faces.max() >= n_vertices):
        raise bad(path, f"a face refers to vertex {int(faces.max())}; the file has {n_vertices} vertices")


def checked_mesh(path, vertices: np.ndarray, faces: np.ndarray, declared: dict[str, int]) -> TriMesh:
    """A TriMesh of what Open3D read, after the post-read checks."""
    v = check_points(path, vertices, declared, allow_nan=False)
    check_faces(path, faces, len(v), declared)
    return TriMesh(v, faces)
