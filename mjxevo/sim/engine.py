"""The batched MJX engine: many robots of different bodies, each with a batch of brains, per call.

    engine = Engine(physics=fast_physics("rotation"), semantics=semantics("reference"))
    result = engine.evaluate(bodies, params, task="rotation")   # params[i]: (n_i, P_i) CPG vectors

Bodies are grouped by template (`templates.TemplateLibrary`; on GPUs small groups are merged into
shared larger templates, `templates.merge_groups`); each group's episodes are padded to a bucket size
so shapes repeat, and run as one jitted, vmapped rollout. Compiled programs are keyed by
(template, bucket, task, duration) and kept for the engine's lifetime; JAX's persistent compilation
cache (on by default, in a user cache directory) makes later processes start warm. Compile time is
measured separately from run time (`EngineStats`).
"""

from __future__ import annotations

import dataclasses
import os
import time
from concurrent.futures import ThreadPoolExecutor
from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from mjxevo.body.tree import Body
from mjxevo.brain.cpg import cpg_network, rk4_map, weight_matrix
from mjxevo.config import REFERENCE_PHYSICS, Physics, Semantics, check_task, semantics as make_semantics
from mjxevo.model import mjcf
from mjxevo.sim.rollout import EpisodeBatch, make_rollout
from mjxevo.sim.templates import Placement, TemplateLibrary, merge_groups, node_boxes, place, template_mjcf
from mjxevo.sim.timing import episode_schedule

DEFAULT_BUCKETS = (32, 128, 512, 2048, 8192)
DEFAULT_GPU_MERGE_BELOW = 1024
# (max_hinges, slack) of the default template library per backend. A GPU compiles each program in
# ~15 s and runs small groups latency-bound, so it wants few, large templates (12 in all; one
# generation of 25 drifted bodies needs 1-3 programs); a CPU is throughput-bound and pays padding in
# full, so it gets many tight ones (93; 13-14 programs per generation).
GPU_LIBRARY = (20, 10.0)
CPU_LIBRARY = (12, 0.34)


def default_library() -> TemplateLibrary:
    """The template library for the default JAX backend (`GPU_LIBRARY` or `CPU_LIBRARY`)."""
    return TemplateLibrary.build(*(CPU_LIBRARY if jax.default_backend() == "cpu" else GPU_LIBRARY))


def default_cache_dir() -> Path:
    base = os.environ.get("MJXEVO_CACHE_DIR") or os.path.join(os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "mjxevo")
    return Path(base) / "jax"


def enable_compilation_cache(path: str | Path | None = None) -> Path:
    """Turn on JAX's persistent compilation cache (process-wide)."""
    path = Path(path) if path is not None else default_cache_dir()
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


@dataclasses.dataclass
class EngineStats:
    compile_s: float = 0.0
    run_s: float = 0.0
    place_s: float = 0.0
    episodes: int = 0
    padded_episodes: int = 0
    physics_steps: int = 0
    sim_seconds: float = 0.0
    nonfinite: int = 0
    programs: int = 0


@dataclasses.dataclass(frozen=True)
class EngineResult:
    """Per body: fitness (n_i,) with -inf for non-finite episodes, and 5 Hz samples (n_i, S, 7) =
    free-joint qpos (x, y, z, qw, qx, qy, qz)."""

    fitness: list[np.ndarray]
    samples: list[np.ndarray]


def check_params(bodies: Sequence[Body], params: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Parameter batches as float64 (n_i, P_i) arrays, one per body, or a ValueError naming the body."""
    if len(bodies) != len(params):
        raise ValueError(f"got {len(bodies)} bodies but {len(params)} parameter batches")
    out = []
    for i, (body, p) in enumerate(zip(bodies, params)):
        p = np.asarray(p, dtype=np.float64)
        n = cpg_network(body).num_params
        if p.ndim != 2 or p.shape[1] != n:
            raise ValueError(f"body {i}: parameters must have shape (n, {n}), got {p.shape}")
        out.append(p)
    return out


class Engine:
    def __init__(
        self,
        physics: Physics = REFERENCE_PHYSICS,
        semantics: Semantics | None = None,
        library: TemplateLibrary | None = None,
        buckets: Sequence[int] = DEFAULT_BUCKETS,
        cache_dir: str | Path | None | bool = None,
        verbose: bool = False,
        compile_threads: int | None = None,
        merge_below: int | None = None,
    ):
        self.physics = physics
        self.semantics = semantics if semantics is not None else make_semantics("reference")
        self.library = library if library is not None else default_library()
        self.buckets = tuple(sorted(buckets))
        if cache_dir is not False:
            enable_compilation_cache(None if cache_dir in (None, True) else cache_dir)
        self.verbose = verbose
        self.compile_threads = compile_threads or max(1, (os.cpu_count() or 2) // 2)
        # Merging small groups into shared templates pays on GPUs (latency-bound at small batches),
        # not on CPUs (throughput-bound: padding costs in proportion).
        self.merge_below = merge_below if merge_below is not None else (0 if jax.default_backend() == "cpu" else DEFAULT_GPU_MERGE_BELOW)
        self.stats = EngineStats()
        self._c_models: dict[int, mujoco.MjModel] = {}
        self._mjx_models: dict[int, mjx.Model] = {}
        self._programs: dict[tuple, object] = {}
        self._placements: dict[tuple[str, int], Placement] = {}
        self._fits: dict[str, list[int]] = {}

    # --- templates and placement -----------------------------------------------------------------
    def template_model(self, index: int) -> mujoco.MjModel:
        if index not in self._c_models:
            xml = template_mjcf(self.library.templates[index], self.semantics, self.physics)
            self._c_models[index] = mujoco.MjModel.from_xml_string(xml)
        return self._c_models[index]

    def _mjx_model(self, index: int) -> mjx.Model:
        if index not in self._mjx_models:
            self._mjx_models[index] = mjx.put_model(self.template_model(index))
        return self._mjx_models[index]

    def placement(self, body: Body, template: int | None = None, xml: str | None = None) -> Placement:
        """The body (whose MJCF is `xml`, if already built) in template `template` (default: the
        smallest that holds it)."""
        xml = xml if xml is not None else mjcf(body, self.semantics, self.physics)
        if template is None:
            template = self.fitting(body, xml)[0]
        key = (xml, template)
        if key not in self._placements:
            self._placements[key] = place(body, self.library, _LazyModels(self), self.semantics, self.physics, xml=xml, template=template)
        return self._placements[key]

    def fitting(self, body: Body, xml: str | None = None) -> list[int]:
        """Templates that hold the body, smallest first."""
        xml = xml if xml is not None else mjcf(body, self.semantics, self.physics)
        if xml not in self._fits:
            tree, _, boxes = node_boxes(body)
            self._fits[xml] = self.library.fitting(tree, boxes)
        return self._fits[xml]

    def assign(self, bodies: Sequence[Body], episodes: Sequence[int], xmls: Sequence[str] | None = None) -> list[int]:
        """Template per body for one call (`templates.merge_groups` with this engine's `merge_below`)."""
        fits = [self.fitting(b, x) for b, x in zip(bodies, xmls if xmls is not None else [None] * len(bodies))]
        return merge_groups(fits, episodes, self.merge_below, self.library.size_key)

    # --- programs ---------------------------------------------------------------------------------
    def _compile_missing(self, examples: dict[tuple, EpisodeBatch]) -> None:
        """Compile the programs not built yet, several at once (XLA compiles in parallel threads)."""
        missing = [k for k in examples if k not in self._programs]
        if not missing:
            return

        def build(key: tuple) -> tuple[tuple, object, float]:
            ti, bucket, task, duration = key
            schedule = episode_schedule(duration, self.physics.timestep)
            # On CPU, episodes run one after another inside the program: vmapped, MJX's batched
            # Cholesky factorisations (jaxlib 0.10 LAPACK kernels) split themselves over XLA's
            # intra-op pool and, when several run at once, wait on each other forever (0 % CPU).
            # Sequential costs ~14 % on 2 cores (batch 32); GPUs keep vmap.
            fn = make_rollout(self._mjx_model(ti), schedule, task, self.semantics, self.library.templates[ti].num_hinges,
                              sequential=jax.default_backend() == "cpu")
            t0 = time.perf_counter()
            compiled = jax.jit(fn).lower(examples[key]).compile()
            return key, compiled, time.perf_counter() - t0

        for ti, *_ in missing:  # C and MJX template models are built on this thread
            self._mjx_model(ti)
        t0 = time.perf_counter()
        workers = max(1, min(len(missing), self.compile_threads))
        with ThreadPoolExecutor(workers) as pool:
            for key, compiled, dt in pool.map(build, missing):
                self._programs[key] = compiled
                self.stats.programs += 1
                if self.verbose:
                    ti, bucket, task, duration = key
                    print(f"[mjxevo] compiled template {ti} ({self.library.templates[ti].num_hinges} hinges) x {bucket} episodes, {task} {duration:g} s: {dt:.1f} s", flush=True)
        self.stats.compile_s += time.perf_counter() - t0

    def bucket(self, n: int) -> int:
        for b in self.buckets:
            if n <= b:
                return b
        return self.buckets[-1]

    # --- evaluation -------------------------------------------------------------------------------
    def evaluate(
        self,
        bodies: Sequence[Body],
        params: Sequence[np.ndarray],
        task: str,
        duration: float | None = None,
        templates: Sequence[int] | None = None,
    ) -> EngineResult:
        """Simulate every (body, parameter row) pair; params[i] has shape (n_i, P_i) for body i.
        `templates` pins each body's template (default: `assign`)."""
        check_task(task)
        params = check_params(bodies, params)
        duration = float(duration if duration is not None else self.semantics.duration(task))
        schedule = episode_schedule(duration, self.physics.timestep)
        t0 = time.perf_counter()
        if templates is not None and len(templates) != len(bodies):
            raise ValueError(f"got {len(bodies)} bodies but {len(templates)} templates")
        xmls = [mjcf(b, self.semantics, self.physics) for b in bodies]
        choice = list(templates) if templates is not None else self.assign(bodies, [len(p) for p in params], xmls)
        placements = [self.placement(b, t, x) for b, t, x in zip(bodies, choice, xmls)]
        self.stats.place_s += time.perf_counter() - t0
        groups: dict[int, list[tuple[int, int]]] = {}
        mats: dict[tuple[int, int], np.ndarray] = {}
        for i, (body, pl, p) in enumerate(zip(bodies, placements, params)):
            net = cpg_network(body)
            for j, row in enumerate(p):
                mats[(i, j)] = rk4_map(weight_matrix(net, row))
                groups.setdefault(pl.template, []).append((i, j))
        fitness = [np.empty(len(p)) for p in params]
        samples = [np.empty((len(p), schedule.num_samples, 7)) for p in params]
        work = []  # (program key, chunk, batch)
        cap = self.buckets[-1]
        for ti, episodes in sorted(groups.items()):
            H = self.library.templates[ti].num_hinges
            for start in range(0, len(episodes), cap):
                chunk = episodes[start : start + cap]
                bucket = self.bucket(len(chunk))
                work.append(((ti, bucket, task, duration), chunk, self._batch(ti, H, chunk, bucket, placements, mats)))
        self._compile_missing({key: batch for key, _, batch in work})
        t1 = time.perf_counter()
        outputs = [self._programs[key](batch) for key, _, batch in work]  # async dispatch, then fetch
        outputs = [(np.asarray(f), np.asarray(s)) for f, s in outputs]
        self.stats.run_s += time.perf_counter() - t1
        for (key, chunk, _), (f, s) in zip(work, outputs):
            for k, (i, j) in enumerate(chunk):
                fitness[i][j] = f[k]
                samples[i][j] = s[k]
            self.stats.episodes += len(chunk)
            self.stats.padded_episodes += key[1]
            self.stats.nonfinite += int(np.sum(~np.isfinite(f[: len(chunk)])))
            self.stats.physics_steps += len(chunk) * schedule.num_steps
            self.stats.sim_seconds += len(chunk) * duration
        return EngineResult(fitness, samples)

    def _batch(self, ti, H, chunk, bucket, placements, mats) -> EpisodeBatch:
        n_act = self.template_model(ti).nu
        E = bucket
        rows = chunk + [chunk[0]] * (E - len(chunk))  # pad with copies; results discarded
        robots = sorted({i for i, _ in rows})
        slot = {i: k for k, i in enumerate(robots)}
        dtype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
        # Robot fields go to the device once per robot and are gathered there per episode (a robot's
        # ~30 candidates share them).
        index = jnp.asarray([slot[i] for i, _ in rows])
        fields = {
            k: jnp.take(jnp.asarray(np.stack([placements[i].fields[k] for i in robots]), dtype=dtype), index, axis=0)
            for k in placements[robots[0]].fields
        }
        cpg = np.zeros((E, 2 * H, 2 * H))
        state = np.zeros((E, 2 * H))
        act = np.full((E, H), n_act, dtype=np.int32)
        joint = np.zeros((E, H), dtype=np.int32)
        mask = np.zeros((E, H), dtype=bool)
        for e, (i, j) in enumerate(rows):
            pl = placements[i]
            n = pl.num_dofs
            idx = np.concatenate([np.arange(n), H + np.arange(n)])
            cpg[e][np.ix_(idx, idx)] = mats[(i, j)]
            state[e, idx] = self.semantics.cpg_initial_state
            act[e, :n] = pl.dof_actuator[:n]
            joint[e, :n] = pl.dof_joint[:n]
            mask[e, :n] = True
        return EpisodeBatch(
            fields=fields,
            cpg_matrix=jnp.asarray(cpg, dtype=dtype),
            cpg_state=jnp.asarray(state, dtype=dtype),
            dof_actuator=jnp.asarray(act),
            dof_joint=jnp.asarray(joint),
            dof_mask=jnp.asarray(mask),
        )


class _LazyModels:
    """Sequence-like access to the engine's template C models, compiling only what is asked."""

    def __init__(self, engine: Engine):
        self._engine = engine

    def __getitem__(self, i: int) -> mujoco.MjModel:
        return self._engine.template_model(i)

    def __len__(self) -> int:
        return len(self._engine.library.templates)
