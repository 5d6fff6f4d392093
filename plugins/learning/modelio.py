"""Model files: ``.npz`` arrays plus a JSON ``meta`` string; never pickle.

``meta`` holds ``format``, ``schema_version``, ``method``, the training parameters and where
the data came from. Loading checks all of them and names the file and the field on a
mismatch (UserInputError, exit 2).
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np

from pipeline_core.engine import write_atomic
from pipeline_core.errors import Issue, UserInputError

MODEL_FORMAT = "earphone-cell theta model"
MODEL_SCHEMA_VERSION = 1


def save_model(path: str | Path, method: str, arrays: dict[str, np.ndarray], meta: dict) -> None:
    """Write ``arrays`` and ``meta`` (method, schema version added) atomically to ``path``."""
    full = {"format": MODEL_FORMAT, "schema_version": MODEL_SCHEMA_VERSION, "method": method, **meta}
    buf = io.BytesIO()
    clean = {k: np.asarray(v, dtype=float) for k, v in arrays.items()}
    np.savez(buf, meta=np.array(json.dumps(full, sort_keys=True)), **clean)
    write_atomic(Path(path), buf.getvalue())


def load_model(path: str | Path, expect_method: str | None = None) -> tuple[dict, dict[str, np.ndarray]]:
    """Read a model file; returns (meta, arrays). Checks format, schema version and method."""
    file = str(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise UserInputError([Issue(file, None, None, "model", "model file not found (make one with "
                                                               "`pipeline train`)")]) from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise UserInputError([Issue(file, None, None, "model", f"not a model file (.npz made by `pipeline train`): "
                                                               f"{exc}")]) from None
    if "meta" not in arrays:
        raise UserInputError([Issue(file, None, None, "meta", "no 'meta' entry: not made by `pipeline train`")])
    try:
        meta = json.loads(str(arrays.pop("meta")))
    except ValueError as exc:
        raise UserInputError([Issue(file, None, None, "meta", f"meta is not JSON: {exc}")]) from None
    if not isinstance(meta, dict) or meta.get("format") != MODEL_FORMAT:
        raise UserInputError([Issue(file, None, None, "format", f"expected format {MODEL_FORMAT!r}, "
                                                                f"got {meta.get('format') if isinstance(meta, dict) else meta!r}")])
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
    missing = [n for n in names if n not in arrays]
    if missing:
        raise UserInputError([Issue(file, None, None, "arrays", f"model file lacks {', '.join(missing)}: "
                                                                "corrupt or from another tool")])
