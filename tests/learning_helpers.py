"""The θ methods of the test process's plugin set, for tests that train and load models in-process."""

from __future__ import annotations

from earphone_plugins.learning.contract import Method
from earphone_plugins.learning.registry import Methods, methods_of
from pipeline_core.plugins import get_plugins


def installed() -> Methods:
    """Every θ method of ``get_plugins()`` (the plugin set ``pipeline`` itself loads)."""
    return methods_of(get_plugins())


def method(name: str) -> Method:
    """The installed θ method ``name``."""
    return installed()[name]
