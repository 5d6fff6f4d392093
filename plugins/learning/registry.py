"""The open registry of θ regressor methods: filled through the hook ``pipeline_register_theta_methods``.

The learning plugin registers its own methods (svr, gpr, adaboost_gpr, contact_gpr) through that
hook exactly as an outside plugin does (``examples/earphone-cell-knn`` adds ``knn_theta``). Every
registered method gets a regressor stage of the same name (:mod:`.stages`), and ``pipeline train``,
``evaluate`` and ``table3`` read the registry. Light on purpose: pydantic only, no fitting code. The
value types a method is made of are in :mod:`.contract`.

The registry lives with its plugin manager (a small plugin object that the learning plugin adds in
``pipeline_addhooks``, :class:`.stages.MethodsPlugin`), so a manager built by a test never sees another
manager's methods.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Callable, Iterator, Mapping
from typing import TYPE_CHECKING, Any

from pydantic import BaseModel

from pipeline_core.errors import Issue, PluginError, UserInputError

from .contract import STAGE_KEYS, Method

if TYPE_CHECKING:
    from pipeline_core.plugins import Plugins

#: name under which the per-manager registry object is registered with the plugin manager
REGISTRY_PLUGIN = "learning.methods"
_NAME = re.compile(r"^[a-z][a-z0-9_]*$")


class MethodRegister:
    """Handed to ``pipeline_register_theta_methods(register)``: call ``register.method(...)`` per method."""

    def __init__(self, methods: dict[str, Method]):
        self._methods = methods
        self.provider = "?"

    def method(self, name: str, *, fit: Callable[..., Any], predictor: Callable[..., Any],
               params: type[BaseModel], description: str = "") -> None:
        """Register method ``name`` (lower-case, digits, ``_``): also the name of its regressor stage,
        of ``pipeline train --method`` and of the ``method`` its model files record."""
        where = f"{self.provider}: theta method {name!r}"
        if not isinstance(name, str) or not _NAME.match(name):
            raise PluginError(f"{where}: a method name is lower-case letters, digits and '_', starting with a letter")
        if not (isinstance(params, type) and issubclass(params, BaseModel)):
            raise PluginError(f"{where}: params must be a pydantic BaseModel subclass, got {params!r}")
        clash = [k for k in STAGE_KEYS if k in params.model_fields]
        if clash:
            raise PluginError(f"{where}: training parameter(s) {', '.join(clash)} clash with the regressor stage's "
                              f"own keys ({', '.join(STAGE_KEYS)}); rename them")
        required = [k for k, f in params.model_fields.items() if f.is_required()]
        if required:
            raise PluginError(f"{where}: training parameter(s) {', '.join(required)} need a default")
        for what, fn in (("fit", fit), ("predictor", predictor)):
            if not callable(fn):
                raise PluginError(f"{where}: {what} must be callable, got {fn!r}")
        if name in self._methods:
            raise PluginError(f"theta method {name!r} is registered twice: by {self._methods[name].provider} "
                              f"and by {self.provider}")
        self._methods[name] = Method(name, params, fit, predictor, description, self.provider)


class MethodRegistry(Mapping[str, Method]):
    """The installed methods by name, in registration order (the learning plugin's first)."""

    def __init__(self, methods: dict[str, Method]):
        self._methods = dict(methods)

    def __getitem__(self, name: str) -> Method:
        return self._methods[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._methods)

    def __len__(self) -> int:
        return len(self._methods)

    def require(self, name: str, where: str = "--method", file: str | None = None) -> Method:
        """The method ``name``; else a UserInputError (exit 2) with a "did you mean" and the installed names."""
        if name in self._methods:
            return self._methods[name]
        msg = f"unknown theta method {name!r}"
        close = difflib.get_close_matches(str(name), list(self._methods), n=1)
        if close:
            msg += f"; did you mean {close[0]!r}?"
        msg += f" (installed: {', '.join(self._methods) or 'none'}; see `pipeline plugins`)"
        raise UserInputError([Issue(file or where, None, None, "method", msg)])


#: the installed methods of one plugin manager, by name (``require`` gives a "did you mean")
Methods = MethodRegistry


def methods_of(plugins: Plugins) -> Methods:
    """The methods registered with the plugin set ``plugins`` (:func:`pipeline_core.plugins.load_plugins`)."""
    plugin = plugins.pm.get_plugin(REGISTRY_PLUGIN)
    if plugin is None:
        raise PluginError("no theta method registry: the plugin `learning` is not loaded "
                          "(see EARPHONE_CELL_PLUGINS in docs/troubleshooting.md)")
    return plugin.registry
