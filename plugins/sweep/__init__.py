"""Sweeps: run a recipe over many seeded, randomised trials (`pipeline sweep`).

Executors are plugins too: `local` (a process pool) and `ray` (an existing Ray cluster or a local
Ray instance; Ray is an optional extra, imported only when that executor is used).
"""

from pipeline_core import hookimpl


@hookimpl
def pipeline_register_executors(register):
    from .executors import LocalExecutor, LocalParams, RayExecutor, RayParams

    register.executor("local", factory=LocalExecutor, params=LocalParams,
                      description="process pool on this machine, trials batched per task")
    register.executor("ray", factory=RayExecutor, params=RayParams,
                      description="Ray actors (ray.init(address=...)); workers keep loaded plugins and models")


@hookimpl
def pipeline_register_commands(cli):
    from .command import sweep

    cli.add_command(sweep)
