"""Hooks of the assembly plugin, added to the plugin manager through ``pipeline_addhooks``.

Any plugin implements them with ``@pipeline_core.hookimpl``, like a core hook; the assembly plugin
registers its own built-in probe strategies through them too.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pipeline_core import hookspec

if TYPE_CHECKING:
    from .probes.registry import ProbeRegister


@hookspec
def pipeline_register_probe_strategies(register: ProbeRegister) -> None:
    """Register phase II probe strategies: ``register.strategy(key, factory=..., params=None, description="")``.

    ``factory(options)`` returns an object with ``probe(motion, R_flat, tilt_deg, attempt) ->
    ContactEstimate`` (:class:`earphone_plugins.assembly.probes.contract.ProbeStrategy`); ``options`` is the
    recipe's block ``stages.<executor>.params.probe.<key>`` validated against ``params`` (a pydantic model; its
    defaults when the recipe sets no block), or None for a strategy registered without ``params``. A recipe
    chooses a strategy by its key, ``probe.mode`` (or ``probe.fallback``); a key registered twice is an error
    naming both plugins. Called once per plugin manager, when the stages are registered (so a recipe's
    ``probe.mode`` and its strategy blocks are checked at validation). Returns nothing.
    """
