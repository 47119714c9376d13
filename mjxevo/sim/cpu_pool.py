"""C MuJoCo episodes on worker processes, for `CpuEngine` and for the MJX engine's small template groups
(`Engine.offloaded`). Imports no JAX, so that a worker does not load it.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from mjxevo.body.tree import Body
from mjxevo.config import Physics, Semantics

# At most this many workers by default: each is a process with MuJoCo and its models.
MAX_DEFAULT_WORKERS = 32


def default_workers(spare: int = 0) -> int:
    """The cores this process may use (affinity, not the host's count), less `spare`, capped."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(MAX_DEFAULT_WORKERS, cores - spare))


def _worker_init() -> None:
    # Workers run C MuJoCo only. Spawning imports the parent's main module, which may import JAX:
    # keep any JAX in a worker on the CPU, off the GPU whose memory the parent's engine holds.
    os.environ["JAX_PLATFORMS"] = "cpu"
    os.environ["CUDA_VISIBLE_DEVICES"] = ""
    if "jax" in sys.modules:
        sys.modules["jax"].config.update("jax_platforms", "cpu")


def process_pool(workers: int) -> ProcessPoolExecutor:
    """Worker processes for C MuJoCo episodes (spawned: forking a process with JAX threads can deadlock)."""
    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_init)


# Jobs a worker gets, about: bodies' episodes differ in cost by 2x and more, and jobs of total/workers
# left workers idle while others ran a body's last job (host_cost_navigation_24_cpu.json: 46.0 s against
# 34.1 s spread evenly; 35.4 s at 16). Finer jobs cost no extra model compiles (each episode compiles its own).
JOBS_PER_WORKER = 16


def job_rows(counts: Sequence[int], workers: int, jobs_per_worker: int = JOBS_PER_WORKER) -> list[tuple[int, slice]]:
    """(body index, its rows) per job: each body's `counts[i]` rows in chunks of about
    total / (jobs_per_worker x workers), so that a few bodies with many rows still fill every worker."""
    per = max(1, -(-sum(counts) // (jobs_per_worker * max(1, workers))))
    return [(i, slice(start, min(start + per, n))) for i, n in enumerate(counts) for start in range(0, n, per)]


def episode_jobs(bodies: Sequence[Body], params: Sequence[np.ndarray], task: str, semantics: Semantics, physics: Physics,
                 duration: float, xml: Callable[[Body], str], workers: int) -> list[tuple[int, slice, tuple]]:
    """(body index, its rows, job) for `episodes`, cut by `job_rows`."""
    texts = [xml(b) for b in bodies]
    return [(i, rows, (bodies[i], params[i][rows], task, semantics, physics, duration, texts[i]))
            for i, rows in job_rows([len(p) for p in params], workers)]


def episodes(job: tuple) -> list[tuple[float, np.ndarray]]:
    """One job's episodes: (fitness, -inf when not finite; samples (S, 7) = position, quaternion)."""
    from mjxevo.sim.cpu import run_episode

    body, rows, task, semantics, physics, duration, xml = job
    out = []
    for p in rows:
        ep = run_episode(body, p, task, semantics, physics, duration, model_xml=xml)
        f = ep.fitness if np.isfinite(ep.fitness) else -np.inf
        out.append((f, np.concatenate([ep.positions, ep.quaternions], axis=1)))
    return out


def timed_episodes(job: tuple) -> tuple[float, list[tuple[float, np.ndarray]]]:
    """`episodes(job)` and when they finished, by `time.time()`: one clock for a host's processes."""
    out = episodes(job)
    return time.time(), out


def fill(fitness: list[np.ndarray], samples: list[np.ndarray], body: int, rows: slice, result: list) -> None:
    """Write one job's `episodes` result into per-body fitness and samples arrays."""
    fitness[body][rows] = [f for f, _ in result]
    if result:
        samples[body][rows] = np.stack([x for _, x in result])
