"""Taught datasets: CSV ``fx,fy,fz,tx,ty,tz,theta_deg`` (+ ignored extra columns) and a JSON sidecar.

Units: N, N·m, degrees. Rows are validated one by one; every problem names the file, the
line (the header is line 1) and the column, and is raised together as a UserInputError
(exit 2). Values that look like the wrong unit are rejected:

* a force beyond the Gamma's sensing range (130 N lateral, 400 N axial, +5 %) -> mN, not N;
* a torque beyond its 10 N·m range (+5 %) -> N·mm, not N·m;
* ``|theta_deg| > 720`` -> not degrees; a whole ``theta_deg`` column within ±2π that spans
  more than 90 "degrees"' worth of radians (π/2) -> radians, not degrees.
"""

from __future__ import annotations

import csv
import io
import json
import math
from array import array
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline_core.errors import Issue, UserInputError
from pipeline_core.files import write_atomic
from pipeline_core.limits import check_regular, describe, limit, read_bounded, refuse

WRENCH_COLUMNS = ("fx", "fy", "fz", "tx", "ty", "tz")
COLUMNS = (*WRENCH_COLUMNS, "theta_deg")
#: per-axis limit beyond which a value is taken for a unit mistake: the Gamma SI-130-10's sensing
#: range (Table II) + 5 %; a healthy sensor saturates there, so a larger reading is not in N / N·m
UNIT_LIMITS = {"fx": (136.5, "N (mN given?)"), "fy": (136.5, "N (mN given?)"), "fz": (420.0, "N (mN given?)"),
               "tx": (10.5, "N·m (N·mm given?)"), "ty": (10.5, "N·m (N·mm given?)"), "tz": (10.5, "N·m (N·mm given?)")}
MIN_ROWS = 3
SIDECAR_SUFFIX = ".json"


@dataclass
class Dataset:
    """A validated dataset: ``wrench`` (n, 6) N and N·m, ``theta_deg`` (n,)."""

    wrench: np.ndarray
    theta_deg: np.ndarray
    path: str = "<memory>"
    extra: dict[str, list[str]] = field(default_factory=dict)
    sidecar: dict | None = None
    #: the files a merged dataset was made of (``concat_datasets``), in order; empty for one file
    parts: list[Dataset] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.theta_deg)

    @property
    def files(self) -> list[Dataset]:
        """The file datasets this one is made of (itself if it was read from one file)."""
        return self.parts or [self]


def sidecar_path(csv_path: Path) -> Path:
    return Path(csv_path).with_suffix(SIDECAR_SUFFIX)


class _TooMany(Exception):
    """Enough problems found: stop reading (limit csv_issues)."""


def _lines(fh, file: str, max_line: int):
    """(line number, text) of each physical line, none longer than ``max_line`` bytes (limit csv_line_bytes)."""
    n = 0
    while True:
        line = fh.readline(max_line + 1)
        if not line:
            return
        n += 1
        if len(line) > max_line and not line.endswith("\n"):
            raise refuse(file, "csv_line_bytes", f"line {n} is longer than {max_line} characters", n, 1)
        yield n, line


def load_dataset(path: str | Path) -> Dataset:
    """Read and validate a taught CSV, streaming, within the csv_* limits (docs/limits.md).
    Raises UserInputError listing every problem (up to limit csv_issues)."""
    path = Path(path)
    file = str(path)
    try:
        check_regular(path, "csv_bytes", what="dataset")
        fh = path.open(encoding="utf-8", newline="")
    except FileNotFoundError:
        raise UserInputError([Issue(file, None, None, "", "dataset file not found")]) from None
    except OSError as exc:
        raise UserInputError([Issue(file, None, None, "", f"cannot read dataset: {exc}")]) from None
    try:
        with fh:
            return _parse(fh, path)
    except UnicodeDecodeError as exc:
        raise UserInputError([Issue(file, None, None, "", f"cannot read dataset: {exc}")]) from None


def _parse(fh, path: Path) -> Dataset:
    file = str(path)
    max_rows, max_cols, max_issues = limit("csv_rows"), limit("csv_columns"), limit("csv_issues")
    lines = _lines(fh, file, limit("csv_line_bytes"))
    expected = ",".join(COLUMNS)
    first = next(lines, None)
    header_row = next(csv.reader([first[1]])) if first else []
    if not header_row or not any(c.strip() for c in header_row):
        raise UserInputError([Issue(file, 1, 1, "", f"empty file; expected the header {expected}")])
    if len(header_row) > max_cols:
        raise refuse(file, "csv_columns", f"the header has {len(header_row)} columns", 1, 1)
    header = [h.strip().lower() for h in header_row]
    issues: list[Issue] = []
    dup = sorted({h for h in header if header.count(h) > 1 and h})
    if dup:
        issues.append(Issue(file, 1, 1, "", f"column(s) {', '.join(dup)} appear twice in the header"))
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        hint = ""
        if all(_is_number(h) for h in header if h):
            hint = " (the first line holds numbers: the header row is missing)"
        issues.append(Issue(file, 1, 1, "", f"missing column(s) {', '.join(missing)}; expected the header "
                                          f"{expected} (extra columns allowed){hint}"))
    if issues:
        raise UserInputError(issues)
    idx = {c: header.index(c) for c in COLUMNS}
    extra_cols = [h for h in header if h and h not in COLUMNS]
    extra_idx = {c: header.index(c) for c in extra_cols}
    values = array("d")
    extra: dict[str, list[str]] = {c: [] for c in extra_cols}
    row_lines: list[int] = []

    def problem(issue: Issue) -> None:
        issues.append(issue)
        if len(issues) >= max_issues:
            raise _TooMany

    n_lines = 1
    try:
        for line, text in lines:
            n_lines = line
            try:
                row = next(csv.reader([text]), [])
            except csv.Error as exc:
                problem(Issue(file, line, 1, "", f"not a CSV row: {exc}"))
                continue
            if not any(c.strip() for c in row):
                continue  # blank line
            if len(row_lines) >= max_rows:
                raise refuse(file, "csv_rows", f"more than {max_rows} data rows", line, 1)
            if len(row) != len(header):
                problem(Issue(file, line, 1, "", f"{len(row)} fields, the header has {len(header)}"))
                continue
            for c in COLUMNS:
                col = idx[c] + 1
                raw = row[idx[c]].strip()
                try:
                    v = float(raw)
                except ValueError:
                    problem(Issue(file, line, col, c, f"not a number: {raw[:40]!r}"))
                    values.append(math.nan)
                    continue
                if not math.isfinite(v):
                    problem(Issue(file, line, col, c, f"not finite: {raw[:40]!r} (NaN and inf are not allowed)"))
                elif c in UNIT_LIMITS and abs(v) > UNIT_LIMITS[c][0]:
                    lim, unit = UNIT_LIMITS[c]
                    problem(Issue(file, line, col, c, f"{v:g} exceeds the sensor's range {lim:g}: "
                                                      f"wrong unit? expected {unit}"))
                elif c == "theta_deg" and abs(v) > 720.0:
                    problem(Issue(file, line, col, c, f"{v:g} is not an angle in degrees (|theta| > 720)"))
                values.append(v)
            row_lines.append(line)
            for c, i in extra_idx.items():
                extra[c].append(row[i])
    except _TooMany:
        issues.append(Issue(file, None, None, "", f"stopped reading after {max_issues} problems; "
                                                  f"{describe('csv_issues')}"))
        raise UserInputError(issues) from None
    n_rows = len(row_lines)
    if not issues and n_rows < MIN_ROWS:
        issues.append(Issue(file, n_lines, 1, "", f"{n_rows} data row(s); at least {MIN_ROWS} are needed"))
    if issues:
        raise UserInputError(issues)
    a = np.array(values, dtype=float).reshape(-1, len(COLUMNS))
    theta = a[:, 6]
    if np.all(np.abs(theta) <= 2 * math.pi + 1e-9) and np.ptp(theta) > math.pi / 2:
        k = int(np.argmax(np.abs(theta)))
        raise UserInputError([Issue(file, row_lines[k], idx["theta_deg"] + 1, "theta_deg",
                                    f"every theta lies within ±2π and they span {np.ptp(theta):.3g}: "
                                    "these look like radians; expected degrees")])
    side = sidecar_path(path)
    sidecar = None
    if side.exists():
        try:
            sidecar = json.loads(read_bounded(side, "csv_bytes", what="sidecar").decode("utf-8"))
        except (OSError, ValueError) as exc:
            raise UserInputError([Issue(str(side), None, None, "", f"sidecar is not valid JSON: {exc}")]) from None
    return Dataset(a[:, :6], a[:, 6], file, extra, sidecar)


def load_datasets(paths) -> Dataset:
    """Read several taught CSVs and stack them in order; the problems of every file are reported together."""
    out, issues = [], []
    for p in paths:
        try:
            out.append(load_dataset(p))
        except UserInputError as exc:
            issues.extend(exc.issues)
    if issues:
        raise UserInputError(issues)
    return concat_datasets(out)


def concat_datasets(datasets: list[Dataset]) -> Dataset:
    """One dataset of the rows of ``datasets`` in order; extra columns kept where every part has them."""
    if len(datasets) == 1:
        return datasets[0]
    common = [c for c in datasets[0].extra if all(c in d.extra for d in datasets[1:])]
    return Dataset(np.vstack([d.wrench for d in datasets]), np.concatenate([d.theta_deg for d in datasets]),
                   " + ".join(d.path for d in datasets), {c: [v for d in datasets for v in d.extra[c]] for c in common},
                   None, list(datasets))


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def dataset_csv(wrench: np.ndarray, theta_deg: np.ndarray, extra: dict[str, list] | None = None) -> str:
    """The CSV text of a dataset (6 decimals for N, 7 for N·m, 4 for degrees)."""
    extra = extra or {}
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([*COLUMNS, *extra])
    for i in range(len(theta_deg)):
        f = wrench[i]
        w.writerow([*(f"{x:.6f}" for x in f[:3]), *(f"{x:.7f}" for x in f[3:6]), f"{theta_deg[i]:.4f}",
                    *(extra[c][i] for c in extra)])
    return buf.getvalue()


def write_dataset(path: str | Path, wrench: np.ndarray, theta_deg: np.ndarray,
                  extra: dict[str, list] | None = None, sidecar: dict | None = None) -> None:
    """Write the CSV (and the JSON sidecar if given), each atomically."""
    path = Path(path)
    write_atomic(path, dataset_csv(np.asarray(wrench, float), np.asarray(theta_deg, float), extra))
    if sidecar is not None:
        write_atomic(sidecar_path(path), json.dumps(sidecar, indent=2, sort_keys=True) + "\n")
