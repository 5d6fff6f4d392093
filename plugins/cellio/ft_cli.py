"""``pipeline serve netft`` (the Net F/T emulator: RDT over UDP and its HTTP configuration on 127.0.0.1) and
``pipeline ft read`` (read a box and print the wrench's mean and std in N and N·m, as a cell engineer checks a
sensor)."""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path

import click
import numpy as np

from pipeline_core.errors import InfrastructureError, Issue, UserInputError

from .netft_config import COUNTS_PER_UNIT_RANGE

AXES = ("fx_n", "fy_n", "fz_n", "tx_nm", "ty_nm", "tz_nm")
MAX_SCRIPT_ROWS = 100_000
MAX_SAMPLES = 1_000_000


def parse_wrench(text: str, where: str = "--wrench") -> np.ndarray:
    try:
        v = np.array([float(x) for x in text.split(",")])
    except ValueError:
        v = np.array([])
    if v.shape != (6,) or not np.all(np.isfinite(v)):
        raise UserInputError([Issue(where, None, None, where.lstrip("-"),
                                    f"expected 6 numbers FX,FY,FZ,TX,TY,TZ (N, N·m), got {text!r}")])
    return v


def load_script(path: str):
    """A scripted wrench from CSV ``t_s,fx_n,fy_n,fz_n,tx_nm,ty_nm,tz_nm`` (header row, t_s increasing):
    linear between rows, held after the last; returns wrench_fn(t)."""
    rows: list[list[float]] = []
    ts: list[float] = []
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None or [h.strip() for h in header] != ["t_s", *AXES]:
            raise UserInputError([Issue(path, 1, 1, "header", f"expected t_s,{','.join(AXES)}, got {header}")])
        for line, row in enumerate(reader, start=2):
            if line > MAX_SCRIPT_ROWS + 1:
                raise UserInputError([Issue(path, line, 1, "rows", f"more than {MAX_SCRIPT_ROWS} rows")])
            try:
                vals = [float(x) for x in row]
            except ValueError:
                vals = []
            if len(vals) != 7 or not all(math.isfinite(x) for x in vals) or (ts and vals[0] <= ts[-1]):
                raise UserInputError([Issue(path, line, 1, "row", "expected 7 finite numbers with t_s increasing, "
                                            f"got {row}")])
            ts.append(vals[0])
            rows.append(vals[1:])
    if not rows:
        raise UserInputError([Issue(path, 2, 1, "rows", "no rows")])
    t_arr, w_arr = np.array(ts), np.array(rows)
    return lambda t: np.array([np.interp(t, t_arr, w_arr[:, i]) for i in range(6)])


@click.command("netft")
@click.option("--host", default="127.0.0.1", show_default=True, help="address to bind (loopback)")
@click.option("--port", type=click.IntRange(0, 65535), default=49152, show_default=True,
              help="RDT UDP port (0 = ephemeral)")
@click.option("--http-port", type=click.IntRange(0, 65535), default=0, show_default=True,
              help="HTTP port of netftapi2.xml and the settings pages (0 = ephemeral; a real box uses 80)")
@click.option("--force-units", type=click.Choice(["N", "lbf", "kgf"]), default="N", show_default=True)
@click.option("--torque-units", type=click.Choice(["Nm", "Nmm", "lbf-in"]), default="Nm", show_default=True)
@click.option("--counts-per-force", type=click.FloatRange(*COUNTS_PER_UNIT_RANGE), default=1_000_000.0,
              show_default=True, help="cfgcpf: counts per force unit")
@click.option("--counts-per-torque", type=click.FloatRange(*COUNTS_PER_UNIT_RANGE), default=1_000_000.0,
              show_default=True, help="cfgcpt: counts per torque unit")
@click.option("--rate-hz", type=click.IntRange(1, 7000), default=1000, show_default=True,
              help="RDT output rate (comrdtrate; the settings page can change it)")
@click.option("--wrench", "wrench", default="0,0,0,0,0,0", show_default=True,
              help="constant wrench FX,FY,FZ,TX,TY,TZ in N and N·m")
@click.option("--script", "script", type=click.Path(dir_okay=False, exists=True), default=None,
              help=f"scripted wrench: CSV t_s,{','.join(AXES)} (replaces --wrench)")
def serve_netft(host, port, http_port, force_units, torque_units, counts_per_force, counts_per_torque, rate_hz,
                wrench, script) -> None:
    """Run the Net F/T emulator until Ctrl-C: RDT over UDP and netftapi2.xml over HTTP (docs/hardware.md)."""
    import ipaddress

    from .netft_emulator import RdtEmulator

    try:
        loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False
    if not loopback:
        raise UserInputError([Issue("--host", None, None, "host", f"{host!r} is not a loopback address: the "
                                    "emulator serves this machine only")])
    w = parse_wrench(wrench)
    fn = load_script(script) if script else (lambda t: w)
    try:
        emu = RdtEmulator(host=host, port=port, rate_hz=float(rate_hz), counts_per_force=counts_per_force,
                          counts_per_torque=counts_per_torque, wrench_fn=fn, force_units=force_units,
                          torque_units=torque_units, http_port=http_port)
    except OSError as exc:
        raise InfrastructureError(f"Net F/T emulator cannot listen on {host} port {port}/{http_port}: {exc}") from None
    try:
        click.echo(f"RDT: {emu.host}:{emu.port} udp ({rate_hz} Hz)")
        click.echo(f"configuration: {emu.config_url} (units {force_units}, {torque_units}; "
                   f"cfgcpf {counts_per_force:g}, cfgcpt {counts_per_torque:g}); Ctrl-C to stop")
        try:
            while True:
                time.sleep(0.2)
        except KeyboardInterrupt:
            click.echo("stopping")
    finally:
        emu.close()


def split_address(text: str, default_port: int = 49152) -> tuple[str, int]:
    host, _, port = text.rpartition(":") if ":" in text else (text, "", "")
    host = host or text
    if port:
        if not port.isdigit() or not 1 <= int(port) <= 65535:
            raise UserInputError([Issue("--address", None, None, "address", f"port {port!r} is not 1..65535")])
        return host, int(port)
    return host, default_port


def read_samples(sensor, n: int, timeout_s: float, deadline: float | None = None) -> np.ndarray:
    """``n`` distinct records (by sequence number) from a started sensor, by ``deadline`` (monotonic s;
    default ``timeout_s`` from now)."""
    out: list[np.ndarray] = []
    last = None
    deadline = time.monotonic() + timeout_s if deadline is None else deadline
    while len(out) < n:
        if time.monotonic() > deadline:
            raise InfrastructureError(f"{sensor.label}: {len(out)} of {n} records within {timeout_s:.1f} s")
        s = sensor.read()
        if s.seq != last:
            out.append(np.asarray(s.wrench, float))
            last = s.seq
        else:
            time.sleep(0.0002)
    return np.array(out)


@click.group("ft")
def ft() -> None:
    """Force/torque sensor tools."""


@ft.command("read")
@click.option("--address", required=True, help="HOST[:PORT] of the Net F/T box (RDT port, default 49152)")
@click.option("--http-port", type=click.IntRange(1, 65535), default=80, show_default=True,
              help="the box's web server (netftapi2.xml)")
@click.option("--samples", type=click.IntRange(1, MAX_SAMPLES), default=1000, show_default=True)
@click.option("--timeout-s", type=click.FloatRange(0.1, 600), default=10.0, show_default=True,
              help="give up if the box's configuration, the stream's start and the samples together take longer")
@click.option("--json", "json_out", type=click.Path(dir_okay=False), default=None,
              help="also write the figures to this file")
def ft_read(address: str, http_port: int, samples: int, timeout_s: float, json_out: str | None) -> None:
    """Read SAMPLES records and print the wrench's mean and std per axis in N and N·m."""
    from pipeline_core.files import write_atomic

    from .netft import NetFtSensor
    from .params import MAX_HTTP_TIMEOUT_S, NetFtParams

    host, port = split_address(address)
    deadline = time.monotonic() + timeout_s
    start_s = min(NetFtParams.model_fields["start_timeout_s"].default, timeout_s / 4)
    # the configuration fetch (one request) and the first record leave the rest of --timeout-s to the samples
    http_s = min(MAX_HTTP_TIMEOUT_S, timeout_s - start_s)
    sensor = NetFtSensor(NetFtParams(host=host, port=port, http_port=http_port, http_timeout_s=http_s,
                                     start_timeout_s=start_s))
    try:
        data = read_samples(sensor, samples, timeout_s, deadline)
        cfg = sensor.config
        status = sensor.read().status
    finally:
        sensor.close()
    mean, std = data.mean(axis=0), data.std(axis=0)
    click.echo(f"{sensor.label}: {samples} records; box units {cfg.force_unit}, {cfg.torque_unit}; "
               f"cfgcpf {cfg.counts_per_force:g}, cfgcpt {cfg.counts_per_torque:g}; RDT {cfg.rdt_rate_hz} Hz; "
               f"filter {cfg.user_filter}; status 0x{status:08x}")
    for i, name in enumerate(AXES):
        unit = "N" if i < 3 else "N·m"
        click.echo(f"  {name:6s} mean {mean[i]:+12.6f} {unit:3s}  std {std[i]:10.6f} {unit}")
    if json_out:
        doc = {"address": f"{host}:{port}", "samples": samples, "box": cfg.summary(), "status": status,
               "mean": dict(zip(AXES, mean.tolist())), "std": dict(zip(AXES, std.tolist())),
               "lost": sensor.lost, "out_of_order": sensor.out_of_order}
        write_atomic(Path(json_out), json.dumps(doc, indent=2) + "\n")
