"""``pipeline serve ur-controller``: the emulated UR controller until Ctrl-C or ``quit`` on stdin.

It prints one ``ready {json}`` line (ports, series, rate) when its servers listen. Lines on stdin are the
operator's console, each answered with one JSON line: ``fault estop|estop_release|protective_stop|
stop_program|local_control|remote_control``, ``fault speed_slider 0.5``, ``fault reduced 0.5``,
``quick_unlock`` (a protective stop may be unlocked at once), ``stats`` (streaming commands received and
executed by the script), ``state``, ``messages``, ``quit``.
"""

from __future__ import annotations

import json
import sys
import threading

import click

from pipeline_core.errors import InfrastructureError, Issue, UserInputError


def _console(emu, stop: threading.Event) -> None:
    for line in sys.stdin:
        words = line.split()
        if not words:
            continue
        reply: dict = {"ok": True}
        try:
            if words[0] == "quit":
                stop.set()
                reply["bye"] = True
            elif words[0] == "fault":
                emu.ctl.inject(words[1], float(words[2]) if len(words) > 2 else None)
            elif words[0] == "quick_unlock":
                emu.ctl.quick_unlock = True
            elif words[0] == "stats":
                reply["stats"] = emu.stats()
                reply["cycles"], reply["late_cycles"] = emu.ctl.cycles, emu.ctl.late_cycles
            elif words[0] == "messages":
                reply["messages"] = list(emu.ctl.messages)
            elif words[0] == "state":
                c = emu.ctl
                reply.update(robot_mode=c.robot_mode, safety_mode=c.safety_mode, runtime_state=c.runtime_state,
                             tcp=c.tcp, q=c.q.tolist(), watchdog_hz=getattr(c.program, "watchdog_hz", 0.0),
                             register_offset=getattr(c.program, "offset", None))
            else:
                reply = {"ok": False, "error": f"unknown console command {words[0]!r}"}
        except (ValueError, IndexError) as exc:
            reply = {"ok": False, "error": str(exc)}
        print(json.dumps(reply), flush=True)
        if stop.is_set():
            return
    stop.set()


@click.command("ur-controller")
@click.option("--series", type=click.Choice(["cb3", "e-series"]), default="e-series", show_default=True,
              help="cb3: controller 3.15 at 125 Hz; e-series: 5.11 at 500 Hz")
@click.option("--host", default="127.0.0.2", show_default=True,
              help="address to bind (ur_rtde's ports are fixed: one emulator per loopback address)")
@click.option("--allow-remote", is_flag=True, help="allow a non-loopback --host (the emulated arm becomes "
              "drivable from the network; a warning says so)")
@click.option("--seed", type=int, default=1, show_default=True, help="the simulated world's seed")
@click.option("--netft/--no-netft", default=True, show_default=True,
              help="also serve the arm's Net F/T box (RDT UDP 49152, HTTP --netft-http-port)")
@click.option("--netft-http-port", type=click.IntRange(0, 65535), default=8080, show_default=True,
              help="the Net F/T box's web page (a real box uses 80, which needs root)")
@click.option("--recipe", type=click.Path(dir_okay=False, exists=True), default=None,
              help="build the world (variant, seed, sim_ur5 params under cell.emulator) from this recipe")
def ur_controller(series: str, host: str, allow_remote: bool, seed: int, netft: bool, netft_http_port: int,
                  recipe: str | None) -> None:
    """Emulate a UR controller (RTDE 30004, script 30003, dashboard 29999) with the sim_ur5 arm behind it."""
    from ..params import bind_problem
    from .emulator import Emulator

    problem = bind_problem(host, allow_remote, "--allow-remote")
    if problem:
        raise UserInputError([Issue("--host", None, None, host, problem)])
    sys.setswitchinterval(0.0005)  # the cycle thread and the connections' threads take turns within a period
    variant, robot_params, recipe_dir = None, None, None
    if recipe:
        variant, robot_params, seed, recipe_dir = _from_recipe(recipe)
    try:
        emu = Emulator(series, host, seed=seed, netft=netft, robot_params=robot_params, variant=variant,
                       recipe_dir=recipe_dir, netft_http_port=netft_http_port).start()
    except OSError as exc:
        raise InfrastructureError(f"ur-controller at {host}: cannot bind ({exc}); another emulator or a "
                                  f"controller already uses this address") from None
    try:
        if allow_remote and bind_problem(host, False, ""):
            click.echo(f"WARNING: the emulated UR controller listens on {host}, reachable from the network: "
                       f"anyone there can drive the simulated arm", err=True)
        info = {"host": host, "series": series, "rate_hz": emu.ctl.rate_hz, "ports": emu.ports,
                "version": ".".join(map(str, emu.ctl.version))}
        click.echo("ready " + json.dumps(info))
        sys.stdout.flush()
        stop = threading.Event()
        threading.Thread(target=_console, args=(emu, stop), daemon=True).start()
        try:
            while not stop.wait(0.2):
                pass
        except KeyboardInterrupt:
            click.echo("stopping")
    finally:
        emu.close()


def _from_recipe(path: str):
    """(variant, SimUR5Params, seed, recipe dir) for the world behind the emulated arm."""
    from pathlib import Path

    import yaml

    from earphone_plugins.sim.params import SimUR5Params
    from pipeline_core.variant import Variant

    data = yaml.safe_load(Path(path).read_text(encoding="utf-8")) or {}
    emu = (data.get("cell") or {}).get("emulator") or {}
    try:
        variant = Variant.model_validate(data.get("variant") or {})
        params = SimUR5Params.model_validate(emu.get("params") or {})
    except ValueError as exc:
        raise UserInputError([Issue(path, None, None, "cell.emulator", str(exc))]) from None
    return variant, params, int(data.get("seed", 1)), Path(path).parent


if __name__ == "__main__":
    ur_controller()
