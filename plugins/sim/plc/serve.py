"""``pipeline serve sim-cell``: the simulated cell's Modbus side on its own, until Ctrl-C."""

from __future__ import annotations

import time

import click

from pipeline_core.errors import InfrastructureError


@click.command("sim-cell")
@click.option("--host", default="127.0.0.1", show_default=True,
              help="address to bind; anything but loopback needs --allow-remote")
@click.option("--allow-remote", is_flag=True, help="allow a non-loopback --host (the servers become reachable "
              "from the network; a warning names them)")
@click.option("--write-client", "write_clients", multiple=True, metavar="ADDR[/BITS]",
              help="client address or network whose writes are accepted (repeat; default: loopback only)")
@click.option("--port", type=click.IntRange(0, 65533), default=0, show_default=True,
              help="master PLC port; slave PLC is PORT+1, robot registers PORT+2 (0 = ephemeral ports)")
@click.option("--unit-id", type=click.IntRange(1, 255), default=None, help="unit id to answer [default: 1]")
@click.option("--scan-travel-s", type=click.FloatRange(0, 60), default=None,
              help="slave PLC ball-screw pass time [default: 0.5]")
@click.option("--brace-interval-s", type=click.FloatRange(0, 60), default=None,
              help="time from a result to the next brace [default: 1.0]")
@click.option("--recipe", "recipe", type=click.Path(dir_okay=False), default=None,
              help="take the register map (and, for sim_plc, the behaviour) from this recipe's cell.plc")
def sim_cell(host: str, allow_remote: bool, write_clients: tuple[str, ...], port: int, unit_id: int | None,
             scan_travel_s: float | None, brace_interval_s: float | None, recipe: str | None) -> None:
    """Run the simulated master PLC, slave PLC and UR registers until Ctrl-C (see docs/hardware.md)."""
    from earphone_plugins.cellio.mbserver import LOOPBACK_CLIENTS, client_filter
    from earphone_plugins.cellio.params import bind_problem
    from earphone_plugins.cellio.regmap import RegisterMap
    from pipeline_core.errors import Issue, UserInputError

    from .cell import SimCell
    from .params import SimBehaviour
    from .peers import MasterPlc

    problem = bind_problem(host, allow_remote, "--allow-remote")
    if problem:
        raise UserInputError([Issue("--host", None, None, host, problem)])
    clients = write_clients or LOOPBACK_CLIENTS
    try:
        client_filter(clients)
    except ValueError as exc:
        raise UserInputError([Issue("--write-client", None, None, "", str(exc))]) from None

    regmap, behaviour, unit = RegisterMap(), SimBehaviour(heartbeat_period_s=0.5, scan_travel_s=0.5,
                                                           brace_delay_s=1.0, brace_interval_s=1.0), 1
    if recipe:
        regmap, behaviour, unit = _from_recipe(recipe, behaviour)
    changes = {k: v for k, v in (("scan_travel_s", scan_travel_s), ("brace_interval_s", brace_interval_s),
                                 ("brace_delay_s", brace_interval_s)) if v is not None}
    behaviour = behaviour.model_copy(update=changes)
    unit = unit_id or unit
    ports = {"master": port, "slave": port + 1, "robot": port + 2} if port else None
    try:
        cell = SimCell(regmap, behaviour, host=host, ports=ports, unit_id=unit, write_clients=clients).start()
    except OSError as exc:
        raise InfrastructureError(str(exc)) from None
    try:
        if bind_problem(host, False, ""):
            reachable = ", ".join(f"{cell.peers[k].name} (port {p})" for k, p in cell.ports.items())
            click.echo(f"warning: bound to {host}: {reachable} are reachable from the network; writes (axis and "
                       f"robot triggers, pose block) are accepted only from {', '.join(clients)}", err=True)
        for key, p in cell.ports.items():
            click.echo(f"{cell.peers[key].name}: {host}:{p} unit {unit}")
        click.echo(f"register map: addressing base {regmap.addressing_base}, poses {regmap.pose_encoding}"
                   + (f" ({regmap.float_word_order} word order)" if regmap.pose_encoding == "float32" else "")
                   + f", slots {', '.join(regmap.pose_slots)} (docs/register_map.md); Ctrl-C to stop")
        seen = 0

        def echo_results() -> int:
            master = cell.peers["master"]
            assert isinstance(master, MasterPlc)  # SimCell starts a MasterPlc as "master"
            results = master.results
            for r in results[seen:]:
                click.echo(f"result: job {r['job_id']} success={r['success']} code={r['code']}")
            return len(results)

        try:
            while True:
                time.sleep(0.2)
                seen = echo_results()
        except KeyboardInterrupt:
            echo_results()
            click.echo("stopping")
    finally:
        cell.close()


def _from_recipe(path: str, behaviour):
    """(register map, behaviour, unit id) from a recipe's ``cell.plc`` block (sim_plc or modbus_plc)."""
    from earphone_plugins.cellio.params import ModbusPlcParams
    from pipeline_core.errors import Issue, UserInputError
    from pipeline_core.plugins import get_plugins
    from pipeline_core.recipe import load_recipe

    from .params import SimPlcParams

    loaded = load_recipe(path, get_plugins().registry, check_files=False)  # only its register map is served
    params = loaded.backend_params.get("plc")
    if isinstance(params, SimPlcParams):
        return params.register_map, params.behaviour, params.unit_id
    if isinstance(params, ModbusPlcParams):
        return params.register_map, behaviour, params.master.unit_id
    raise UserInputError([Issue(path, None, None, "cell.plc",
                                "no sim_plc or modbus_plc block; serve sim-cell takes its register map from it")])


def add_serve_command(cli) -> None:
    """Add ``serve sim-cell`` to the shared ``serve`` group (other plugins add their servers beside it)."""
    from pipeline_core.cli import add_subcommand

    add_subcommand(cli, "serve", sim_cell, help="Run simulated devices as network servers.")
