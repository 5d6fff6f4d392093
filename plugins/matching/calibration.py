"""Scanner-to-robot calibration: ``T_base_scanner`` from scans of a known target.

Procedure (docs/matching.md, "Calibration"): put a target whose mesh you have (a housing works)
at K >= 1 poses ``T_base_target_k`` known in the base frame (taught with the TCP or held by the
robot), scan it each time and match it: ``T_scanner_target_k``. Then every target point X gives
a pair (``T_scanner_target_k X``, ``T_base_target_k X``); the rigid transform that maps the first
set onto the second in the least-squares sense (Kabsch/Umeyama on the union of all poses' model
points) is ``T_base_scanner``. Using many points of each pose, rather than averaging K 4x4
estimates, weights rotation and translation consistently.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pipeline_core.errors import Issue, UserInputError


def kabsch(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """4x4 rigid T minimising sum |T src - dst|^2 (both (N, 3), N >= 3 non-collinear)."""
    cs, cd = src.mean(0), dst.mean(0)
    H = (src - cs).T @ (dst - cd)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, cd - R @ cs
    return T


def calibrate_T_base_scanner(T_scanner_target: list[np.ndarray], T_base_target: list[np.ndarray],
                             target_points_mm: np.ndarray) -> tuple[np.ndarray, dict]:
    """``T_base_scanner`` from K matched target poses and their known base poses.

    Returns the transform and residuals: ``rms_mm`` / ``max_mm`` over the target points.
    """
    if len(T_scanner_target) != len(T_base_target) or not T_scanner_target:
        raise UserInputError("calibration needs as many matched target poses as known base poses (>= 1)")
    X = np.asarray(target_points_mm, float)
    src = np.vstack([X @ T[:3, :3].T + T[:3, 3] for T in T_scanner_target])
    dst = np.vstack([X @ T[:3, :3].T + T[:3, 3] for T in T_base_target])
    T = kabsch(src, dst)
    res = np.linalg.norm(src @ T[:3, :3].T + T[:3, 3] - dst, axis=1)
    return T, {"rms_mm": float(np.sqrt(np.mean(res**2))), "max_mm": float(res.max()), "poses": len(T_base_target)}


def check_transform(T, source: str, field: str) -> np.ndarray:
    """A 4x4 rigid transform or a UserInputError naming ``source`` and ``field``."""
    try:
        M = np.asarray(T, dtype=float)
    except (TypeError, ValueError):
        raise UserInputError([Issue(source, None, None, field, "expected a 4x4 list of numbers")]) from None
    if M.shape != (4, 4) or not np.all(np.isfinite(M)):
        raise UserInputError([Issue(source, None, None, field, f"expected a finite 4x4 matrix, got shape {M.shape}")])
    R = M[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-4 or np.linalg.det(R) < 0 or np.abs(M[3] - [0, 0, 0, 1]).max() > 1e-9:
        raise UserInputError([Issue(source, None, None, field,
                                    "not a rigid transform (rotation block must be orthonormal, det +1, "
                                    "last row 0 0 0 1)")])
    return M


def load_calibration(path: str | Path) -> np.ndarray:
    """``T_base_scanner`` (mm) from a JSON file ``{"T_base_scanner": [[4 rows of 4]], "units": "mm"}``."""
    from pipeline_core.limits import read_bounded

    path = Path(path)
    try:
        data = json.loads(read_bounded(path, "recipe_bytes", what="calibration file").decode("utf-8"))
    except FileNotFoundError:
        raise UserInputError([Issue(str(path), None, None, "", "calibration file not found")]) from None
    except UnicodeDecodeError as exc:
        raise UserInputError([Issue(str(path), None, None, "", f"not UTF-8 text: {exc}")]) from None
    except json.JSONDecodeError as exc:
        raise UserInputError([Issue(str(path), exc.lineno, exc.colno, "", f"invalid JSON: {exc.msg}")]) from None
    if not isinstance(data, dict) or "T_base_scanner" not in data:
        raise UserInputError([Issue(str(path), None, None, "T_base_scanner", "missing (expected a 4x4 matrix in mm)")])
    if data.get("units", "mm") != "mm":
        raise UserInputError([Issue(str(path), None, None, "units", f"expected 'mm', got {data.get('units')!r}")])
    return check_transform(data["T_base_scanner"], str(path), "T_base_scanner")


def save_calibration(path: str | Path, T_base_scanner: np.ndarray, info: dict) -> None:
    from pipeline_core.files import write_atomic

    doc = {"T_base_scanner": np.asarray(T_base_scanner).tolist(), "units": "mm", **info}
    write_atomic(Path(path), json.dumps(doc, indent=2) + "\n")


def calibrate_from_manifest(manifest: Path, seed: int = 0) -> tuple[np.ndarray, dict]:
    """Run the calibration described by a YAML manifest (paths relative to it)::

        target_mesh: target.stl        # or  target: left_housing | right_housing | horn (parametric)
        min_score: 0.6
        observations:
          - scan: scan_0.ply           # the target on a flat support, scanner frame, mm
            T_base_target: [[1, 0, 0, 450], [0, 1, 0, -120], [0, 0, 1, 21], [0, 0, 0, 1]]
    """
    import yaml

    from pipeline_core.limits import read_bounded
    from pipeline_core.yamlpos import safe_load_bounded

    from .brace import match_scene
    from .cache import variant_models
    from .io import read_model_mesh, read_scene
    from .model import build_model

    src = str(manifest)
    try:
        doc = safe_load_bounded(read_bounded(manifest, "recipe_bytes", what="manifest").decode("utf-8"), src)
    except UnicodeDecodeError as exc:
        raise UserInputError([Issue(src, None, None, "", f"not UTF-8 text: {exc}")]) from None
    except FileNotFoundError:
        raise UserInputError([Issue(src, None, None, "", "manifest not found")]) from None
    except yaml.YAMLError as exc:
        raise UserInputError([Issue(src, None, None, "", f"invalid YAML: {exc}")]) from None
    if not isinstance(doc, dict) or not isinstance(doc.get("observations"), list) or not doc["observations"]:
        raise UserInputError([Issue(src, None, None, "observations", "expected a non-empty list")])
    base = Path(manifest).resolve().parent
    if "target_mesh" in doc:
        model = build_model(read_model_mesh(base / str(doc["target_mesh"])), "target")
    elif doc.get("target") in ("left_housing", "right_housing", "horn"):
        from pipeline_core.variant import Variant

        model = variant_models(Variant())[doc["target"]]
    else:
        raise UserInputError([Issue(src, None, None, "target_mesh", "give target_mesh (a file) or "
                                    "target: left_housing | right_housing | horn")])
    min_score = float(doc.get("min_score", 0.6))
    T_st, T_bt = [], []
    for k, ob in enumerate(doc["observations"]):
        where = f"observations[{k}]"
        if not isinstance(ob, dict) or "scan" not in ob or "T_base_target" not in ob:
            raise UserInputError([Issue(src, None, None, where, "expected {scan: FILE, T_base_target: 4x4}")])
        T_bt.append(check_transform(ob["T_base_target"], src, f"{where}.T_base_target"))
        pts = read_scene(base / str(ob["scan"]))
        res = match_scene(pts, {"t": [model]}, {"t": 1}, seed)
        if not res.instances or res.instances[0].score < min_score:
            got = f"score {res.instances[0].score:.3f}" if res.instances else "; ".join(res.rejected)
            raise UserInputError([Issue(src, None, None, f"{where}.scan",
                                        f"target not found in {ob['scan']} ({got}, min_score {min_score})")])
        T_st.append(res.instances[0].T_in_part)
    T, info = calibrate_T_base_scanner(T_st, T_bt, model.top_points_mm)
    return T, info
