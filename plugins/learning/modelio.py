"""Model files: ``.npz`` arrays plus a JSON ``meta`` string; never pickle.

``meta`` holds ``format``, ``schema_version``, ``method``, the training parameters and where
the data came from. Loading checks all of them and names the file and the field on a
mismatch (UserInputError, exit 2).
"""

from __future__ import annotations

import io
import json
import re
import zipfile
from pathlib import Path

import numpy as np

from pipeline_core.errors import Issue, UserInputError
from pipeline_core.files import write_atomic
from pipeline_core.limits import check_regular, limit, refuse

MODEL_FORMAT = "earphone-cell theta model"
MODEL_SCHEMA_VERSION = 1


def save_model(path: str | Path, method: str, arrays: dict[str, np.ndarray], meta: dict) -> None:
    """Write ``arrays`` and ``meta`` (method, schema version added) atomically to ``path``."""
    full = {"format": MODEL_FORMAT, "schema_version": MODEL_SCHEMA_VERSION, "method": method, **meta}
    buf = io.BytesIO()
    clean = {k: np.asarray(v, dtype=float) for k, v in arrays.items()}
    np.savez(buf, allow_pickle=False, meta=np.array(json.dumps(full, sort_keys=True)), **clean)
    write_atomic(Path(path), buf.getvalue())


_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,63}")


def _bad(file: str, field: str, msg: str) -> UserInputError:
    return UserInputError([Issue(file, None, None, field, f"not a model file (.npz made by `pipeline train`): {msg}")])


def check_members(path: str | Path) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """Name, dtype and shape of every member of a model ``.npz``, read from the headers alone,
    before any array is loaded: names are identifiers, no object dtype (that is pickle), each
    declared size within limit model_array_bytes (meta: model_meta_bytes) and equal to what the
    member holds (a forged or torn header is refused)."""
    file = str(path)
    out: dict[str, tuple[tuple[int, ...], np.dtype]] = {}
    with zipfile.ZipFile(path) as zf:
        infos = zf.infolist()
        if len(infos) > limit("model_members"):
            raise refuse(file, "model_members", f"{len(infos)} arrays", field="arrays")
        for info in infos:
            name = info.filename[:-4] if info.filename.endswith(".npy") else None
            if name is None or not _NAME.fullmatch(name) or name in out:
                raise _bad(file, "arrays", f"member {info.filename[:80]!r} is not an array of a model file")
            cap_name = "model_meta_bytes" if name == "meta" else "model_array_bytes"
            cap = limit(cap_name)
            if info.file_size > cap + 4096:
                raise refuse(file, cap_name, f"array {name!r} holds {info.file_size} bytes", field=name)
            with zf.open(info) as fp:
                try:
                    version = np.lib.format.read_magic(fp)
                    if version == (1, 0):
                        shape, fortran, dtype = np.lib.format.read_array_header_1_0(fp, max_header_size=4096)
                    else:
                        shape, fortran, dtype = np.lib.format.read_array_header_2_0(fp, max_header_size=4096)
                except (ValueError, OSError, EOFError, SyntaxError) as exc:
                    raise _bad(file, name, f"array {name!r} has no valid .npy header: {exc}") from None
                header_len = fp.tell()
            if dtype.hasobject:
                raise _bad(file, name, f"array {name!r} has dtype {dtype}: object arrays (pickle) are refused")
            want = "U" if name == "meta" else "f"
            if dtype.kind != want:
                raise _bad(file, name, f"array {name!r} has dtype {dtype}; expected "
                                       f"{'a unicode string' if want == 'U' else 'floating point'}")
            if len(shape) > 4 or any(d < 0 for d in shape):
                raise _bad(file, name, f"array {name!r} has shape {shape}; expected at most 4 dimensions")
            nbytes = int(np.prod(shape, dtype=object)) * dtype.itemsize
            if nbytes > cap:
                raise refuse(file, cap_name, f"array {name!r} declares shape {shape} ({nbytes} bytes)", field=name)
            if header_len + nbytes != info.file_size:
                raise _bad(file, name, f"array {name!r} declares shape {shape} ({nbytes} bytes) but the member "
                                       f"holds {info.file_size - header_len}: torn or forged")
            out[name] = (tuple(shape), dtype)
    return out


def load_model(path: str | Path, expect_method: str | None = None) -> tuple[dict, dict[str, np.ndarray]]:
    """Read a model file; returns (meta, arrays). Checks every member's header (:func:`check_members`)
    before loading any, then format, schema version and method."""
    file = str(path)
    try:
        check_regular(path, "model_bytes", what="model file", field="model")
        check_members(path)
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise UserInputError([Issue(file, None, None, "model", "model file not found (make one with "
                                                               "`pipeline train`)")]) from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, zipfile.LargeZipFile, NotImplementedError) as exc:
        raise UserInputError([Issue(file, None, None, "model", f"not a model file (.npz made by `pipeline train`): "
                                                               f"{exc}")]) from None
    if "meta" not in arrays:
        raise UserInputError([Issue(file, None, None, "meta", "no 'meta' entry: not made by `pipeline train`")])
    try:
        meta = json.loads(str(arrays.pop("meta")))
    except ValueError as exc:
        raise UserInputError([Issue(file, None, None, "meta", f"meta is not JSON: {exc}")]) from None
    if not isinstance(meta, dict) or meta.get("format") != MODEL_FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else meta
        raise UserInputError([Issue(file, None, None, "format", f"expected format {MODEL_FORMAT!r}, got {got!r}")])
    if meta.get("schema_version") != MODEL_SCHEMA_VERSION:
        raise UserInputError([Issue(file, None, None, "schema_version",
                                    f"model schema version {meta.get('schema_version')!r}; this pipeline reads "
                                    f"{MODEL_SCHEMA_VERSION}: retrain with `pipeline train`")])
    if expect_method is not None and meta.get("method") != expect_method:
        raise UserInputError([Issue(file, None, None, "method",
                                    f"model was trained with method {meta.get('method')!r}, but the stage is "
                                    f"{expect_method!r}: retrain with `pipeline train --method {expect_method}` "
                                    "or use the matching stage")])
    return meta, arrays


def require(arrays: dict[str, np.ndarray], names: tuple[str, ...], file: str) -> None:
    """The arrays a predictor needs are there, with shapes that fit together (n training rows of d
    inputs: ``X`` (n, d), ``x_mean``/``x_scale`` (d,), ``alpha``/``coef`` (n, k), ``L`` (n, n),
    ``A`` (T, n, k)), so a forged file is refused here, not by a failing product later."""
    missing = [n for n in names if n not in arrays]
    if missing:
        raise UserInputError([Issue(file, None, None, "arrays", f"model file lacks {', '.join(missing)}: "
                                                                "corrupt or from another tool")])
    if arrays.get("X") is not None:
        _check_shapes(arrays, file)
    check_values(arrays, file)


def _check_shapes(arrays: dict[str, np.ndarray], file: str) -> None:
    shapes = {k: tuple(np.shape(v)) for k, v in arrays.items()}
    problems = []
    if len(shapes["X"]) != 2:
        problems.append(f"X has shape {shapes['X']}, expected (rows, inputs)")
    else:
        n, d = shapes["X"]
        for k in ("x_mean", "x_scale"):
            if k in shapes and shapes[k] != (d,):
                problems.append(f"{k} has shape {shapes[k]}, expected ({d},)")
        for k in ("alpha", "coef"):
            if k in shapes and (len(shapes[k]) != 2 or shapes[k][0] != n):
                problems.append(f"{k} has shape {shapes[k]}, expected ({n}, outputs)")
        if "L" in shapes and shapes["L"] != (n, n):
            problems.append(f"L has shape {shapes['L']}, expected ({n}, {n})")
        if "A" in shapes and (len(shapes["A"]) != 3 or shapes["A"][1] != n):
            problems.append(f"A has shape {shapes['A']}, expected (members, {n}, outputs)")
    if problems:
        raise UserInputError([Issue(file, None, None, "arrays", f"model arrays do not fit together: "
                                                                f"{'; '.join(problems)}")])


#: largest magnitude of any value in a model file; real models stay below 1e4 (standardised inputs, sin/cos
#: or degree targets, noise >= 1e-6), and below this no product of a prediction can overflow
MODEL_VALUE_MAX = 1e9
#: arrays whose every value is a scale, a kernel parameter or a spread: > 0 (x_scale 0 divides by zero,
#: a length scale 0 makes the kernel NaN) or, for a noise level and a spread, >= 0
_POSITIVE = ("x_scale", "y_scale", "length", "s2", "gamma", "radius_mad", "res_scale", "std_scale")
_NON_NEGATIVE = ("noise", "spread")


def check_values(arrays: dict[str, np.ndarray], file: str) -> None:
    """Every value finite and within :data:`MODEL_VALUE_MAX`, scales and kernel parameters positive and the
    Cholesky factor ``L`` with a positive diagonal, so a forged or corrupt file is refused by name (exit 2)
    instead of making every prediction NaN."""
    for name, value in arrays.items():
        a = np.asarray(value)
        if a.dtype.kind not in "fiu" or a.size == 0:
            continue
        a = a.astype(float, copy=False)
        bad = ~np.isfinite(a)
        if bad.any():
            raise _value(file, name, a, bad, "is not finite")
        big = np.abs(a) > MODEL_VALUE_MAX
        if big.any():
            raise _value(file, name, a, big, f"exceeds {MODEL_VALUE_MAX:g} in magnitude")
        if name in _POSITIVE and (a <= 0).any():
            raise _value(file, name, a, a <= 0, "must be > 0 (a scale or kernel parameter)")
        if name in _NON_NEGATIVE and (a < 0).any():
            raise _value(file, name, a, a < 0, "must be >= 0")
    L = arrays.get("L")
    if L is not None and np.ndim(L) == 2 and len(L) and (np.diag(L) <= 0).any():
        d = np.diag(L)
        raise _value(file, "L", d, d <= 0, "on the diagonal must be > 0 (a Cholesky factor)")


def _value(file: str, name: str, a: np.ndarray, bad: np.ndarray, what: str) -> UserInputError:
    where = np.argwhere(bad)
    idx = tuple(int(i) for i in where[0])
    shown = f"{name}[{', '.join(map(str, idx))}]" if a.ndim else name
    return UserInputError([Issue(file, None, None, name, f"{shown} = {float(a[idx])!r} {what} "
                                                         f"({len(where)} of {a.size} values); the file is "
                                                         f"corrupt or forged: retrain with `pipeline train`")])
