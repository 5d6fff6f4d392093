"""The learning plugin's own hook, added to the plugin manager in ``pipeline_addhooks`` (pytest's
``pytest_addhooks`` pattern). Implement it with ``@pipeline_core.hookimpl``; mark the implementation
``optionalhook=True`` if your plugin should also load when the learning plugin is disabled.
tests/test_learning_registry.py exercises it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pipeline_core import hookspec

if TYPE_CHECKING:
    from .registry import MethodRegister


@hookspec
def pipeline_register_theta_methods(register: MethodRegister) -> None:
    """Contribute θ regressor methods.

    Called once per plugin manager, plugin by plugin, when its stages are registered (the learning
    plugin's ``pipeline_register_stages`` asks for the table ``registry.THETA_METHODS``). Call
    ``register.method(name, fit=, predictor=, params=, description=)`` for each method (see
    ``earphone_plugins.learning.contract.Method`` for the contract of ``fit`` and ``predictor``). Each
    method becomes a regressor stage ``name``, a ``pipeline train --method name`` and a ``pipeline
    evaluate --methods`` entry; its model files record ``method: name``. Returns nothing; a name
    registered twice is an error naming both providers.
    """
