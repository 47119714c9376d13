"""The engine API on CPU MuJoCo (C): same `evaluate` as the MJX `Engine`, one episode per process task.

For tests, small runs and the smoke config: no compilation, exact reference physics available.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from mjxevo.body.tree import Body
from mjxevo.config import REFERENCE_PHYSICS, Physics, Semantics, check_task, semantics as make_semantics
from mjxevo.model import mjcf
from mjxevo.sim.engine import EngineResult, EngineStats, check_params
from mjxevo.sim.timing import episode_schedule


def _worker_init() -> None:
    # Worker processes run C MuJoCo only: keep JAX (imported with mjxevo) off the GPU, whose memory
    # the parent's engine holds.
    os.environ["JAX_PLATFORMS"] = "cpu"
    os.environ["CUDA_VISIBLE_DEVICES"] = ""


def process_pool(workers: int) -> ProcessPoolExecutor:
    """Worker processes for C MuJoCo episodes (spawned: forking a process with JAX threads can deadlock)."""
    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_init)


def episode_jobs(bodies: Sequence[Body], params: Sequence[np.ndarray], task: str, semantics: Semantics, physics: Physics,
                 duration: float, xml: Callable[[Body], str], workers: int) -> list[tuple[int, slice, tuple]]:
    """(body index, its rows, job) for `_episodes`: each body's rows in chunks of about total/workers,
    so that a few bodies with many rows still fill every worker."""
    per = max(1, -(-sum(len(p) for p in params) // max(1, workers)))
    out = []
    for i, (body, p) in enumerate(zip(bodies, params)):
        text = xml(body)
        for start in range(0, len(p), per):
            rows = slice(start, min(start + per, len(p)))
            out.append((i, rows, (body, p[rows], task, semantics, physics, duration, text)))
    return out


def _episodes(job: tuple) -> list[tuple[float, np.ndarray]]:
    from mjxevo.sim.cpu import run_episode

    body, rows, task, semantics, physics, duration, xml = job
    out = []
    for p in rows:
        ep = run_episode(body, p, task, semantics, physics, duration, model_xml=xml)
        f = ep.fitness if np.isfinite(ep.fitness) else -np.inf
        out.append((f, np.concatenate([ep.positions, ep.quaternions], axis=1)))
    return out


class CpuEngine:
    """`workers` processes (default: all cores; 1 = in this process)."""

    def __init__(self, physics: Physics = REFERENCE_PHYSICS, semantics: Semantics | None = None, workers: int | None = None):
        self.physics = physics
        self.semantics = semantics if semantics is not None else make_semantics("reference")
        self.workers = workers or os.cpu_count() or 1
        self.stats = EngineStats()
        self._pool: ProcessPoolExecutor | None = None

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def evaluate(self, bodies: Sequence[Body], params: Sequence[np.ndarray], task: str, duration: float | None = None) -> EngineResult:
        check_task(task)
        params = check_params(bodies, params)
        duration = float(duration if duration is not None else self.semantics.duration(task))
        jobs = episode_jobs(bodies, params, task, self.semantics, self.physics, duration,
                            lambda b: mjcf(b, self.semantics, self.physics), self.workers)
        t0 = time.perf_counter()
        if self.workers == 1:
            results = [_episodes(j) for _, _, j in jobs]
        else:
            if self._pool is None:
                self._pool = process_pool(self.workers)
            results = list(self._pool.map(_episodes, [j for _, _, j in jobs]))
        self.stats.run_s += time.perf_counter() - t0
        schedule = episode_schedule(duration, self.physics.timestep)
        steps = schedule.num_steps
        fitness = [np.empty(len(p)) for p in params]
        samples = [np.empty((len(p), schedule.num_samples, 7)) for p in params]
        for (i, rows, _), r in zip(jobs, results):
            fitness[i][rows] = [f for f, _ in r]
            if r:
                samples[i][rows] = np.stack([x for _, x in r])
        n = sum(len(f) for f in fitness)
        self.stats.episodes += n
        self.stats.padded_episodes += n
        self.stats.physics_steps += n * steps
        self.stats.sim_seconds += n * duration
        self.stats.nonfinite += int(sum(np.sum(~np.isfinite(f)) for f in fitness))
        return EngineResult(fitness, samples)

    def __enter__(self) -> CpuEngine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["CpuEngine", "EngineResult", "EngineStats"]
