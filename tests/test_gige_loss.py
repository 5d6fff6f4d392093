"""GigE Vision device loss at every moment, against Aravis's emulator over real GVCP/GVSP on 127.0.0.1:
before discovery, between discovery and opening, just after the last frame. Each ends clearly, promptly,
and never blocks the caller on a dead device's GVCP retries."""

from __future__ import annotations

import time

import pytest
from gige_helpers import emulator, need_aravis, recipe_params

from earphone_plugins.gige import profiler as profiler_mod
from earphone_plugins.gige.profiler import CLOSE_WAIT_S, GigeProfiler
from pipeline_core.errors import EXIT_INFRA, InfrastructureError

ID = "Aravis-Fake-C5EMU01"


def test_a_device_named_by_address_is_found_as_soon_as_it_answers():
    with emulator():
        t0 = time.monotonic()
        prof = GigeProfiler(recipe_params(device="127.0.0.1"))
        dt = time.monotonic() - t0
        try:
            assert prof.found.id == ID and prof.found.serial == "C5EMU01"  # Aravis's own ID, from the ack
        finally:
            prof.close()
    assert dt < 0.9, dt  # no full discovery pass (about 1 s by itself)


@pytest.mark.parametrize("device", ["127.0.0.1", ID])
def test_a_device_lost_before_discovery_fails_within_the_default_timeout(device):
    need_aravis()
    from earphone_plugins.gige.emulator import gvcp_lock

    with gvcp_lock():  # no emulator: nothing answers on 127.0.0.1:3956
        t0 = time.monotonic()
        with pytest.raises(InfrastructureError, match=rf"{device!r} not found within 1 s") as e:
            GigeProfiler(recipe_params(device=device))
        dt = time.monotonic() - t0
    assert e.value.exit_code == EXIT_INFRA and "answered discovery" in str(e.value)
    assert dt < 2.0, dt  # the default timeout (1 s), not 3 s


def test_a_device_lost_while_it_is_opened_is_named_lost_not_controlled(monkeypatch):
    with emulator() as emu:
        real = profiler_mod.choose_device

        def found_then_gone(*args, **kwargs):
            hit = real(*args, **kwargs)
            emu.kill()  # it answered discovery; now power is cut
            return hit

        monkeypatch.setattr(profiler_mod, "choose_device", found_then_gone)
        with pytest.raises(InfrastructureError) as e:
            GigeProfiler(recipe_params(device="127.0.0.1"))
    msg = str(e.value)
    assert e.value.exit_code == EXIT_INFRA
    assert "stopped answering while it was being opened" in msg and "link or power lost" in msg
    assert "another program" not in msg and ID in msg


class _KillAfterLast:
    """The stream, with the device dying right after its last frame was received."""

    def __init__(self, stream, emu, frames):
        self.stream, self.emu, self.left = stream, emu, frames
        self.t_kill = None

    def timeout_pop_buffer(self, timeout_us):
        buf = self.stream.timeout_pop_buffer(timeout_us)
        self.left -= 1
        if self.left == 0:
            self.emu.kill()
            self.t_kill = time.monotonic()
        return buf

    def __getattr__(self, name):
        return getattr(self.stream, name)


def test_a_device_lost_just_after_the_last_frame_blocks_nothing():
    with emulator() as emu:
        prof = GigeProfiler(recipe_params())
        try:
            prof.arm()
            proxy = _KillAfterLast(prof._stream, emu, prof._n_frames)
            prof._stream = proxy
            scan = prof.finish()
            t_finish = time.monotonic() - proxy.t_kill
        finally:
            t0 = time.monotonic()
            prof.close()
            t_close = time.monotonic() - t0
    assert scan.meta["n_profiles"] == 721  # the pass is whole: its frames all came
    assert t_finish < 1.0, t_finish  # decoding, not the dead device's stop_acquisition retries
    assert t_close < 2 * CLOSE_WAIT_S + 0.2, t_close  # leave_control and the finalizers run in a daemon thread


def test_a_run_whose_device_dies_after_the_last_frame_ends_at_once(tmp_path, monkeypatch):
    from gige_helpers import RECIPE

    from pipeline_core.engine import Engine
    from pipeline_core.plugins import get_plugins
    from pipeline_core.recipe import load_recipe

    loaded = load_recipe(str(RECIPE), get_plugins().registry, ["stages.0.params.rescans=0"])
    with emulator() as emu:
        proxies = []
        real_arm = GigeProfiler.arm

        def arm(self, expected_profiles=None):
            real_arm(self, expected_profiles)
            self._stream = _KillAfterLast(self._stream, emu, self._n_frames)
            proxies.append(self._stream)

        monkeypatch.setattr(GigeProfiler, "arm", arm)
        code, report = Engine(loaded, get_plugins(), tmp_path / "run", 0).run()
        t_end = time.monotonic()
    assert code == 0, report["failure"]  # every frame of the pass arrived: the scan is whole
    assert t_end - proxies[0].t_kill < 1.5, t_end - proxies[0].t_kill
    assert (tmp_path / "run" / "report.json").exists()


def test_the_next_pass_of_a_device_lost_after_the_last_frame_fails_within_1_s_of_the_frame_timeout():
    with emulator() as emu:
        prof = GigeProfiler(recipe_params())
        try:
            prof.arm()
            proxy = _KillAfterLast(prof._stream, emu, prof._n_frames)
            prof._stream = proxy
            prof.finish()
            t0 = time.monotonic()
            with pytest.raises(InfrastructureError, match=r"stopped answering .*link or power lost") as e:
                prof.arm()  # the line's next brace
            dt = time.monotonic() - t0
        finally:
            prof.close()
    assert e.value.exit_code == EXIT_INFRA and ID in str(e.value) and "127.0.0.1" in str(e.value)
    assert dt < prof.p.frame_timeout_s + 1.0, dt
