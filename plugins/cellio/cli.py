"""``pipeline serve sim-cell``: the simulated cell's Modbus side on its own, until Ctrl-C."""

from __future__ import annotations

import time

import click

from pipeline_core.errors import InfrastructureError


@click.command("sim-cell")
@click.option("--host", default="127.0.0.1", show_default=True, help="address to bind (0.0.0.0 for the LAN)")
@click.option("--port", type=click.IntRange(0, 65533), default=0, show_default=True,
              help="master PLC port; slave PLC is PORT+1, robot registers PORT+2 (0 = ephemeral ports)")
@click.option("--unit-id", type=click.IntRange(1, 255), default=1, show_default=True)
@click.option("--scan-travel-s", type=click.FloatRange(0, 60), default=0.5, show_default=True,
              help="slave PLC ball-screw pass time")
@click.option("--brace-interval-s", type=click.FloatRange(0, 60), default=1.0, show_default=True,
              help="time from a result to the next brace")
def sim_cell(host: str, port: int, unit_id: int, scan_travel_s: float, brace_interval_s: float) -> None:
    """Run the simulated master PLC, slave PLC and UR registers until Ctrl-C (see docs/hardware.md)."""
    from .params import SimBehaviour
    from .regmap import RegisterMap
    from .simcell import SimCell

    ports = {"master": port, "slave": port + 1, "robot": port + 2} if port else None
    behaviour = SimBehaviour(scan_travel_s=scan_travel_s, brace_interval_s=brace_interval_s,
                             brace_delay_s=brace_interval_s, heartbeat_period_s=0.5)
    try:
        cell = SimCell(RegisterMap(), behaviour, host=host, ports=ports, unit_id=unit_id).start()
    except OSError as exc:
        raise InfrastructureError(str(exc)) from None
    try:
        for key, p in cell.ports.items():
            click.echo(f"{cell.peers[key].name}: {host}:{p} unit {unit_id}", nl=True)
        click.echo("register map: docs/register_map.md (addressing base 0, fixed-point poses); Ctrl-C to stop")
        seen = 0

        def echo_results() -> int:
            results = cell.peers["master"].results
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


def add_serve_commands(cli: click.Group) -> None:
    """Add ``serve sim-cell``; joins an existing ``serve`` group if another plugin made one."""
    serve = cli.commands.get("serve")
    if not isinstance(serve, click.Group):

        @click.group("serve")
        def serve() -> None:
            """Run simulated devices as network servers."""

        cli.add_command(serve)
    serve.add_command(sim_cell)
