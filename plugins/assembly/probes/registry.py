"""The registry of phase II's probe strategies, one per plugin manager.

Strategies are registered by key through the assembly plugin's hook
``pipeline_register_probe_strategies(register)`` (:mod:`earphone_plugins.assembly.hookspecs`); the
built-in ``wobble``, ``tilt_steps``, ``two_tilt`` and ``learned`` are registered the same way as any plugin's,
each with its own params model: a recipe sets a strategy's parameters in the block named by its key
(``probe.<key>``), checked against that model when the recipe is validated
(:func:`earphone_plugins.assembly.stage.params_for`).
"""

from __future__ import annotations

import difflib
from collections.abc import Callable
from dataclasses import dataclass

from pydantic import BaseModel

from pipeline_core.errors import PluginError

from .contract import ProbeStrategy, options_block


@dataclass(frozen=True)
class StrategyInfo:
    key: str
    factory: Callable[[BaseModel | None], ProbeStrategy]  # factory(options) -> ProbeStrategy
    params: type[BaseModel] | None
    description: str
    provider: str


class ProbeStrategies:
    """The registered strategies, by key."""

    def __init__(self) -> None:
        self.infos: dict[str, StrategyInfo] = {}

    def keys(self) -> list[str]:
        return sorted(self.infos)

    def info(self, key: str) -> StrategyInfo:
        """The strategy ``key``; a KeyError whose message names the closest key otherwise."""
        if key not in self.infos:
            close = difflib.get_close_matches(key, self.keys(), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise KeyError(f"no probe strategy {key!r}{hint} (registered: {', '.join(self.keys()) or 'none'})")
        return self.infos[key]

    def build(self, key: str, probe: BaseModel) -> ProbeStrategy:
        """A strategy instance for the recipe's ``probe`` block: its factory gets ``probe.<key>``, the block
        the recipe's validation checked against the strategy's params model (its defaults when ``probe``
        carries no such block), or None for a strategy without a params model."""
        info = self.info(key)
        strategy = info.factory(None if info.params is None else options_block(probe, key, info.params))
        if not isinstance(strategy, ProbeStrategy):
            raise TypeError(f"probe strategy {key!r} ({info.provider}) built {strategy!r}, which has no probe()")
        return strategy


class ProbeRegister:
    """Handed to ``pipeline_register_probe_strategies(register)``: ``register.strategy(key, factory, ...)``."""

    def __init__(self, strategies: ProbeStrategies) -> None:
        self._strategies = strategies
        self.provider = "?"

    def strategy(self, key: str, *, factory: Callable[[BaseModel | None], ProbeStrategy],
                 params: type[BaseModel] | None = None, description: str = "") -> None:
        """Register ``key``. ``factory(options)`` returns a :class:`ProbeStrategy`; ``options`` is the recipe's
        ``probe.<key>`` block validated against ``params`` (None when the strategy declares no params model)."""
        if not isinstance(key, str) or not key.isidentifier():
            raise PluginError(f"{self.provider}: probe strategy key {key!r} is not an identifier")
        if params is not None and not (isinstance(params, type) and issubclass(params, BaseModel)):
            raise PluginError(f"{self.provider}: probe strategy {key!r} params must be a pydantic BaseModel "
                              f"subclass, got {params!r}")
        if key in self._strategies.infos:
            other = self._strategies.infos[key].provider
            raise PluginError(f"probe strategy {key!r} is registered twice: by {other} and by {self.provider}")
        self._strategies.infos[key] = StrategyInfo(key, factory, params, description, self.provider)


#: name under which the per-manager strategies object is registered with the plugin manager
REGISTRY_PLUGIN = "assembly.probe_strategies"


class StrategiesPlugin:
    """Added to the plugin manager by the assembly plugin's ``pipeline_addhooks``: collects the probe
    strategies of that manager (once, on first use, after every plugin is registered), so a manager built
    by a test never sees another manager's strategies."""

    def __init__(self, pm) -> None:
        self._pm = pm
        self._strategies: ProbeStrategies | None = None

    @property
    def strategies(self) -> ProbeStrategies:
        if self._strategies is None:
            from pipeline_core.plugins import call_registration

            strategies = ProbeStrategies()
            call_registration(self._pm.hook.pipeline_register_probe_strategies, ProbeRegister(strategies))
            self._strategies = strategies
        return self._strategies


def strategies_of(pm) -> ProbeStrategies:
    """The probe strategies registered with plugin manager ``pm`` (its assembly plugin added the hook)."""
    plugin = pm.get_plugin(REGISTRY_PLUGIN)
    if plugin is None:
        raise PluginError("no probe-strategy registry: the plugin `assembly` is not loaded "
                          "(see EARPHONE_CELL_PLUGINS in docs/troubleshooting.md)")
    return plugin.strategies


__all__ = ["REGISTRY_PLUGIN", "ProbeRegister", "ProbeStrategies", "StrategiesPlugin", "StrategyInfo", "strategies_of"]
