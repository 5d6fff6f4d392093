"""Dead-peer detection while the PC matches: the simulated cell's scan-and-match recipe with the line's
Modbus side (``cellio_sim_scan`` + ``surface_match``), a peer killed (its server gone) or frozen (it stops
answering, as a stopped process) while ``surface_match`` runs. The figure is the time from the peer's death
to the end of the matching stage with exit 3; the baseline, measured in the same process, is the matching
stage's own wall time with every peer alive: what a fault noticed only at the link's next request (after
the stage) costs at least. One more case kills the slave PLC while the scan stage runs (the axis pass and
the scanner computing its profiles).

    OMP_NUM_THREADS=1 python -m benchmarks.bench_peers [--quick]
"""

from __future__ import annotations

import argparse
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from benchmarks.common import Figure, print_table
from pipeline_core import hookimpl

ROOT = Path(__file__).resolve().parents[1]
RECIPE = """extends: {base}
schema_version: 3
name: bench_peers
stages:
  - {{kind: matcher, plugin: surface_match, name: match, params: {{min_score: 0.9, ambiguity_max: 0.985}}}}
"""


class _Killer:
    """Kills or freezes ``peer`` ``delay_s`` after the matching stage starts; records when, and when the
    stage ended with an error."""

    def __init__(self, peer: str | None, how: str, delay_s: float, stage: str = "match"):
        self.peer, self.how, self.delay_s, self.stage = peer, how, delay_s, stage
        self.t_dead: float | None = None
        self.t_error: float | None = None
        self.match_wall_s: float | None = None
        self.error: BaseException | None = None
        self.code: int | None = None
        self.failure: str | None = None

    def _kill(self, cell) -> None:
        peer = cell.peers[self.peer]
        if self.how == "kill":
            cell.call(peer.stop)
        else:
            peer.reply_delay_s = 60.0
        self.t_dead = time.monotonic()

    @hookimpl
    def pipeline_stage_start(self, stage, context):
        if stage.instance_name == self.stage and self.peer is not None:
            threading.Timer(self.delay_s, self._kill, args=(context.plc.cell,)).start()

    @hookimpl
    def pipeline_stage_end(self, stage, context, wall_s):
        if stage.instance_name == "match":
            self.match_wall_s = wall_s

    @hookimpl
    def pipeline_stage_error(self, stage, context, error):
        if stage.instance_name == self.stage:
            self.t_error, self.error = time.monotonic(), error


def _run(peer: str | None, how: str = "kill", delay_s: float = 0.3, stage: str = "match") -> _Killer:
    from pipeline_core.engine import Engine
    from pipeline_core.plugins import load_plugins
    from pipeline_core.recipe import load_recipe

    killer = _Killer(peer, how, delay_s, stage)
    plugins = load_plugins(extra=[("bench_peers", killer)])
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench_peers.yaml"
        path.write_text(RECIPE.format(base=ROOT / "recipes" / "cellio_sim_scan.yaml"))
        loaded = load_recipe(path, plugins.registry, ["stages.match.params.min_score=0.0"])
        code, report = Engine(loaded, plugins, Path(tmp) / "out", human_report=False).run()
    killer.code, killer.failure = code, report["failure"]
    return killer


def collect(quick: bool = False) -> list[Figure]:
    _run(None)  # prepares the matching models (kept in the model cache)
    match_s = _run(None).match_wall_s or float("nan")
    figs = [Figure("peers", "surface_match stage (models cached), every peer alive", match_s, "s")]
    repeats = 1 if quick else 3
    cases = (("robot", "kill", "match"), ("slave", "freeze", "match"), ("master", "kill", "match"),
             ("slave", "kill", "scan"))
    for peer, how, stage in cases:
        times, codes = [], []
        for i in range(repeats):
            k = _run(peer, how, delay_s=0.05 + 0.1 * i, stage=stage)  # early in the stage: it cannot end first
            codes.append(k.code)
            times.append(k.t_error - k.t_dead if k.t_error is not None and k.t_dead is not None else float("nan"))
            if k.code != 3:
                print(f"bench_peers: {peer} {how}: exit {k.code}, {k.failure}")
        doing = "matching" if stage == "match" else "the scanner finishes its pass"
        figs.append(Figure("peers", f"{peer} {'killed' if how == 'kill' else 'frozen'} while {doing}: run ended "
                           f"after (worst of {repeats}, exit {'/'.join(map(str, sorted(set(codes))))})",
                           float(np.nanmax(times)), "s", "matching stage's wall time", match_s, target="< 0.5 s"))
    return figs


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bench_peers")
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    print_table(collect(a.quick), "dead peer while matching")


if __name__ == "__main__":
    main()
