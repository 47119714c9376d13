"""The engine API on CPU MuJoCo (C): same `evaluate` as the MJX `Engine`, one episode per process task.

For tests, small runs and the smoke config: no compilation, exact reference physics available.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from mjxevo.body.tree import Body
from mjxevo.config import REFERENCE_PHYSICS, Physics, Semantics, check_task, semantics as make_semantics
from mjxevo.model import mjcf
from mjxevo.sim.cpu_pool import default_workers, episode_jobs, episodes, fill, process_pool
from mjxevo.sim.engine import EngineResult, EngineStats, check_params
from mjxevo.sim.timing import episode_schedule


class CpuEngine:
    """`workers` processes (default: the cores this process may use, at most 32; 1 = in this process)."""

    def __init__(self, physics: Physics = REFERENCE_PHYSICS, semantics: Semantics | None = None, workers: int | None = None):
        self.physics = physics
        self.semantics = semantics if semantics is not None else make_semantics("reference")
        self.workers = workers or default_workers()
        self.stats = EngineStats()
        self._pool: ProcessPoolExecutor | None = None

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def evaluate(self, bodies: Sequence[Body], params: Sequence[np.ndarray], task: str, duration: float | None = None) -> EngineResult:
        check_task(task)
        params = check_params(bodies, params)
        duration = float(duration if duration is not None else self.semantics.duration(task))
        jobs = episode_jobs(bodies, params, task, self.semantics, self.physics, duration,
                            lambda b: mjcf(b, self.semantics, self.physics), self.workers)
        t0 = time.perf_counter()
        if self.workers == 1:
            results = [episodes(j) for _, _, j in jobs]
        else:
            if self._pool is None:
                self._pool = process_pool(self.workers)
            results = list(self._pool.map(episodes, [j for _, _, j in jobs]))
        self.stats.run_s += time.perf_counter() - t0
        schedule = episode_schedule(duration, self.physics.timestep)
        fitness = [np.empty(len(p)) for p in params]
        samples = [np.empty((len(p), schedule.num_samples, 7)) for p in params]
        for (i, rows, _), r in zip(jobs, results):
            fill(fitness, samples, i, rows, r)
        for f in fitness:
            self.stats.count(f, len(f), schedule.num_steps, duration)
        return EngineResult(fitness, samples)

    def __enter__(self) -> CpuEngine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["CpuEngine", "EngineResult", "EngineStats"]
