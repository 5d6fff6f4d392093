"""The table of phase II's probe strategies (:data:`STRATEGIES`), one per plugin manager.

Strategies are registered by key through the assembly plugin's hook
``pipeline_register_probe_strategies(register)`` (:mod:`earphone_plugins.assembly.hookspecs`); the
built-in ``wobble``, ``tilt_steps``, ``two_tilt`` and ``learned`` are registered the same way as any plugin's,
each with its own params model: a recipe sets a strategy's parameters in the block named by its key
(``probe.<key>``), checked against that model when the recipe is validated
(:func:`earphone_plugins.assembly.stage.params_for`). The table has the core's one shape
(:class:`pipeline_core.tables.Table`: a key registered twice names both plugins, an unknown key gets the
closest one); ``register.table(STRATEGIES)`` or ``plugins.registry.table(STRATEGIES)`` gives it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from pydantic import BaseModel

from pipeline_core.errors import PluginError
from pipeline_core.tables import Table, TableRegister, TableSpec

from .contract import ProbeStrategy, options_block


@dataclass(frozen=True)
class StrategyInfo:
    key: str
    factory: Callable[[BaseModel | None], ProbeStrategy]  # factory(options) -> ProbeStrategy
    params: type[BaseModel] | None
    description: str
    provider: str


#: the probe strategies of one plugin manager, by key
ProbeStrategies = Table[str, StrategyInfo]


def build_strategy(strategies: ProbeStrategies, key: str, probe: BaseModel) -> ProbeStrategy:
    """An instance of strategy ``key`` for the recipe's ``probe`` block: its factory gets ``probe.<key>``, the
    block the recipe's validation checked against the strategy's params model (its defaults when ``probe``
    carries no such block), or None for a strategy without a params model."""
    info = strategies.lookup(key)
    strategy = info.factory(None if info.params is None else options_block(probe, key, info.params))
    if not isinstance(strategy, ProbeStrategy):
        raise TypeError(f"probe strategy {key!r} ({info.provider}) built {strategy!r}, which has no probe()")
    return strategy


class ProbeRegister(TableRegister[str, StrategyInfo]):
    """Handed to ``pipeline_register_probe_strategies(register)``: ``register.strategy(key, factory, ...)``."""

    def strategy(self, key: str, *, factory: Callable[[BaseModel | None], ProbeStrategy],
                 params: type[BaseModel] | None = None, description: str = "") -> None:
        """Register ``key``. ``factory(options)`` returns a :class:`ProbeStrategy`; ``options`` is the recipe's
        ``probe.<key>`` block validated against ``params`` (None when the strategy declares no params model)."""
        if not isinstance(key, str) or not key.isidentifier():
            raise PluginError(f"{self.provider}: probe strategy key {key!r} is not an identifier")
        if params is not None and not (isinstance(params, type) and issubclass(params, BaseModel)):
            raise PluginError(f"{self.provider}: probe strategy {key!r} params must be a pydantic BaseModel "
                              f"subclass, got {params!r}")
        self.add(key, StrategyInfo(key, factory, params, description, self.provider))


STRATEGIES = TableSpec("pipeline_register_probe_strategies", "probe strategy", ProbeRegister, sort_names=True)


__all__ = ["STRATEGIES", "ProbeRegister", "ProbeStrategies", "StrategyInfo", "build_strategy"]
