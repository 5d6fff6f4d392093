"""Sweep executors: how batches of trials are spread over processes or a cluster."""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from pipeline_core.ending import die_with_parent
from pipeline_core.errors import InfrastructureError


class LocalParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    jobs: int = Field(0, ge=0, description="worker processes (0: one per core)")


class LocalExecutor:
    """A process pool (spawned workers, so no simulator state is inherited by fork), one compute thread per
    worker (:mod:`.threads`); every worker dies with the sweep (:func:`die_with_parent`); ``jobs: 1`` runs
    in this process."""

    def __init__(self, params: LocalParams):
        self.jobs = params.jobs or os.cpu_count() or 1

    @property
    def workers(self) -> int:
        return self.jobs

    def map_batches(self, fn: Callable[[Any], Any], batches: Iterable[Any]) -> Iterator[Any]:
        from .threads import pinned_env

        batches = list(batches)
        if self.jobs == 1:
            with pinned_env():
                for b in batches:
                    yield fn(b)
            return
        ctx = mp.get_context("spawn")
        with pinned_env(), ProcessPoolExecutor(max_workers=self.jobs, mp_context=ctx, initializer=die_with_parent,
                                               initargs=(os.getpid(),)) as pool:
            pending = {pool.submit(fn, b) for b in batches}
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    yield f.result()


class RayParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    address: str | None = Field(None, description="Ray cluster address (None: start a local instance)")
    workers: int = Field(0, ge=0, description="actors (0: the cluster's CPUs)")


class RayExecutor:
    """Ray actors that live for the whole sweep, so plugins and compiled models stay loaded."""

    def __init__(self, params: RayParams):
        try:
            import ray
        except ImportError:
            raise InfrastructureError("the ray executor needs Ray: pip install 'earphone-cell[ray]'") from None
        self._ray = ray
        self._started = False
        if not ray.is_initialized():
            try:
                ray.init(address=params.address, include_dashboard=False, log_to_driver=False,
                         configure_logging=False, num_cpus=None if params.address else os.cpu_count())
            except (ConnectionError, RuntimeError) as exc:
                raise InfrastructureError(f"Ray cluster at {params.address or 'local'} unreachable: {exc}") from exc
            self._started = True
        self.n = params.workers or max(1, int(ray.cluster_resources().get("CPU", 1)))

    @property
    def workers(self) -> int:
        return self.n

    def map_batches(self, fn: Callable[[Any], Any], batches: Iterable[Any]) -> Iterator[Any]:
        ray = self._ray
        from ray.util import ActorPool

        from .threads import worker_env

        class Worker:
            """Lives for the sweep: plugins, prepared models and imports stay loaded between batches."""

            def __init__(self, cwd: str, env: dict[str, str]):
                os.environ.update(env)  # one thread each (Ray sets OMP_NUM_THREADS=1 at start too); no runtime_env
                if os.path.isdir(cwd):  # recipes and data files are named relative to the driver's folder
                    os.chdir(cwd)

            def run(self, f, batch):
                return f(batch)

        actor = ray.remote(num_cpus=1)(Worker)  # not as a decorator: mypy ignores class decorators' types
        pool = ActorPool([actor.remote(os.getcwd(), worker_env()) for _ in range(self.n)])
        try:
            yield from pool.map_unordered(lambda a, b: a.run.remote(fn, b), list(batches))
        finally:
            if self._started:
                ray.shutdown()
