"""The regressor methods this plugin offers, by name, and the model files they read and write.

One table drives the stages, ``pipeline train`` and ``pipeline evaluate``: adding a method is
one entry here (its training parameters, fit function and closed-form predictor).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from pydantic import BaseModel, ValidationError

from pipeline_core.errors import Issue, UserInputError

from .adaboost import AdaBoostGprParams, AdaBoostGprPredictor, fit_adaboost_gpr
from .contact_gpr import ContactGprParams, ContactGprPredictor, fit_contact_gpr
from .dataset import Dataset
from .modelio import load_model, save_model
from .regressors import Fitted, GprParams, GprPredictor, SvrParams, SvrPredictor, fit_gpr, fit_svr


@dataclass(frozen=True)
class Method:
    name: str
    params: type[BaseModel]
    fit: Callable[..., Fitted]
    predictor: type
    description: str


METHODS: dict[str, Method] = {m.name: m for m in (
    Method("svr", SvrParams, fit_svr, SvrPredictor, "SVR, RBF kernel, on (sin θ, cos θ) — Table III baseline"),
    Method("gpr", GprParams, fit_gpr, GprPredictor, "GPR, Matern 3/2 (eq. 9), LML hyper-parameters, eq. 8 std"),
    Method("adaboost_gpr", AdaBoostGprParams, fit_adaboost_gpr, AdaBoostGprPredictor,
           "AdaBoost-based GPR (Algorithm 1), closed-form eq. 10-11 predictor"),
    Method("contact_gpr", ContactGprParams, fit_contact_gpr, ContactGprPredictor,
           "physics-informed (T = p × F contact point) + MAD outlier rejection + residual GP"),
)}


def method(name: str) -> Method:
    if name not in METHODS:
        raise UserInputError([Issue("--method", None, None, "method", f"unknown method {name!r}; "
                                                                     f"known: {', '.join(METHODS)}")])
    return METHODS[name]


def parse_params(name: str, values: dict, where: str = "--param") -> BaseModel:
    """Validate training parameters for ``name``; errors name the key."""
    m = method(name)
    try:
        return m.params.model_validate(values)
    except ValidationError as exc:
        issues = [Issue(where, None, None, ".".join(map(str, e["loc"])), e["msg"]) for e in exc.errors()]
        raise UserInputError(issues) from None


def train(name: str, ds: Dataset, params: BaseModel | None = None) -> Fitted:
    m = method(name)
    p = params if params is not None else m.params()
    return m.fit(ds.wrench, ds.theta_deg, p)


def _sha256(path: str) -> str | None:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def save(fitted: Fitted, path: str | Path, params: BaseModel, ds: Dataset) -> None:
    meta = {
        "params": params.model_dump(mode="json"),
        "info": _jsonable(fitted.info),
        "data": {"path": ds.path, "n": len(ds), "sha256": _sha256(ds.path), "sidecar": ds.sidecar},
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }
    save_model(path, fitted.method, fitted.arrays, meta)


def predictor(fitted: Fitted):
    return METHODS[fitted.method].predictor(fitted.arrays)


def load_predictor(path: str | Path, expect_method: str | None = None):
    meta, arrays = load_model(path, expect_method)
    name = meta.get("method")
    if name not in METHODS:
        raise UserInputError([Issue(str(path), None, None, "method", f"unknown method {name!r} in model file")])
    pred = METHODS[name].predictor(arrays, str(path))
    pred.meta = meta
    return pred


def _jsonable(x):
    import numpy as np

    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x
