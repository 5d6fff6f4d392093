"""The ``wrench_guard`` satisfies the declared guard contract, :class:`pipeline_core.interfaces.SafetyGuard`:
every member of the Protocol exists on it with a compatible signature, and ``isinstance`` says so."""

from __future__ import annotations

import inspect
import types
import typing

import pytest
from assembly_helpers import ScriptedRobot, ScriptedSensor

from earphone_plugins.safety.guard import GuardParams, WrenchGuard, build_guard
from pipeline_core.context import RunState
from pipeline_core.interfaces import SafetyGuard

#: what the Protocol declares today; a new member must be added here and to every guard
EXPECTED = {"robot", "event", "tripped", "read", "trip", "set_phase", "reset_stream"}


def _members(proto: type) -> set[str]:
    names = set(proto.__dict__.get("__annotations__", {}))
    names |= {n for n, v in vars(proto).items()
              if not n.startswith("_") and (inspect.isfunction(v) or isinstance(v, property))}
    return names


def _guard() -> WrenchGuard:
    robot = ScriptedRobot()
    ctx = types.SimpleNamespace(robot=robot, ft_sensor=ScriptedSensor(robot), state=RunState())
    return build_guard(GuardParams(), ctx)  # as the engine builds it from the registry's factory


def test_the_protocol_declares_the_members_the_executor_uses():
    assert _members(SafetyGuard) == EXPECTED


def test_wrench_guard_is_a_safety_guard_at_run_time():
    guard = _guard()
    assert isinstance(guard, SafetyGuard)
    assert guard.event is None and guard.tripped is False
    assert callable(guard.robot.getActualTCPPose)  # the guarded view of the robot
    # runtime_checkable really checks: an object lacking one member is not a guard
    partial = types.SimpleNamespace(**{n: getattr(guard, n) for n in EXPECTED - {"reset_stream"}})
    assert not isinstance(partial, SafetyGuard)


@pytest.mark.parametrize("name", sorted(n for n in EXPECTED if inspect.isfunction(vars(SafetyGuard).get(n))))
def test_every_protocol_method_has_a_compatible_signature(name):
    want = inspect.signature(getattr(SafetyGuard, name))
    have = inspect.signature(getattr(WrenchGuard, name))
    want_hints = typing.get_type_hints(getattr(SafetyGuard, name))
    have_hints = typing.get_type_hints(getattr(WrenchGuard, name))
    wp, hp = list(want.parameters.values()), list(have.parameters.values())
    assert [p.name for p in hp[:len(wp)]] == [p.name for p in wp], f"{name}: parameters {have} vs {want}"
    for w, h in zip(wp, hp):
        assert h.kind == w.kind, f"{name}({w.name}): {h.kind} vs {w.kind}"
        assert h.default == w.default, f"{name}({w.name}): default {h.default!r} vs {w.default!r}"
        if w.name in want_hints:
            assert have_hints.get(w.name) == want_hints[w.name], f"{name}({w.name}): annotation"
    extra = hp[len(wp):]
    assert all(p.default is not inspect.Parameter.empty or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
               for p in extra), f"{name}: extra parameters without defaults {extra}"
    assert have_hints.get("return") == want_hints.get("return"), f"{name}: return annotation"


def test_the_protocol_properties_and_attributes_match():
    guard = _guard()
    for name in EXPECTED:
        assert hasattr(guard, name), name
    prop = vars(WrenchGuard)["tripped"]
    assert isinstance(prop, property)
    want = typing.get_type_hints(vars(SafetyGuard)["tripped"].fget)["return"]
    assert typing.get_type_hints(prop.fget)["return"] == want
    assert guard.event is None
    assert typing.get_origin(typing.get_type_hints(SafetyGuard)["event"]) in (typing.Union, types.UnionType)
