"""The batched MJX engine: many robots of different bodies, each with a batch of brains, per call.

    engine = Engine(physics=fast_physics("rotation"), semantics=semantics("reference"))
    result = engine.evaluate(bodies, params, task="rotation")   # params[i]: (n_i, P_i) CPG vectors

Bodies are grouped by template (`templates.TemplateLibrary`; on GPUs small groups are merged into
shared larger templates, `templates.merge_groups`); each group's episodes are padded to a bucket size
so shapes repeat, and run as one jitted, vmapped rollout. Compiled programs are keyed by
(template, bucket, task, duration) and kept for the engine's lifetime; JAX's persistent compilation
cache (on by default, in a user cache directory) makes later processes start warm. Each (template,
task, duration) is traced once for any episode count (`jax.export`, symbolic batch) and the trace is
kept in that directory too, since tracing MJX's step for a large template takes longer than loading
its compiled code. Compile time is measured separately from run time (`EngineStats`).

`impl` picks MJX's implementation: "jax" (default) or "warp" (MuJoCo Warp; the template's robot
fields are Warp's per-world model fields, and Warp's kernels are cached next to JAX's programs).

`cpu_below` (default 4 on a GPU, 0 on a CPU): a template group of fewer bodies runs on C MuJoCo worker
processes (`cpu_pool`, `cpu_workers` of them) while the programs run, since on a GPU a small group's
program takes about as long as a large one's. `cpu_group_episodes` (default 1,536 on a GPU, 0 on a
CPU) and `cpu_group_share` (0.1 on a GPU, 0 on a CPU): the small groups always go; of the others, all
but the one with the most episodes join them, smallest first, while all the episodes sent there, the
small groups' included, total at most the larger of `cpu_group_episodes` and that share of the call's
episodes (`Engine.offloaded`; 0 `cpu_group_episodes` turns this off). Call `close()` (or use the
engine as a context manager) to stop the workers.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
import os
import threading
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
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
from mjxevo.sim import cpu_pool
from mjxevo.sim.hinge_trees import MAX_NON_CORE_MODULES
from mjxevo.sim.rollout import WARP_DROPPED, EpisodeBatch, make_rollout, placed, warp_data
from mjxevo.sim.templates import Placement, TemplateLibrary, merge_groups, node_boxes, place, template_mjcf
from mjxevo.sim.timing import episode_schedule

# Episode-count buckets, x1.5-x2 apart: a group pads to the next one (a run's 25 x 30 = 750 to 768, not
# 2048), since padded episodes cost run time once a batch fills the device.
DEFAULT_BUCKETS = (32, 64, 128, 256, 512, 768, 1024, 1536, 2048, 3072, 4096, 6144, 8192)
# MuJoCo Warp: every 512 above 2,048. Its programs share the template's kernels and compile in 4-5 s
# (H100), and a chunk of thousands of episodes runs in proportion to its padded size (H100, a sweep's
# rotation rounds: 8,192 slots 2.18 ms a step, 6,144 slots 1.74 ms), so 4,380 episodes in 6,144
# slots paid 40 % padding (sweep8_rotation_gen01_warp_h100.json); in 4,608 they pay 5 %.
# Up to 16,384 (every 1,024 above 8,192): a sweep's navigation round has thousands of episodes in one
# template, and a study-sized round of diverse bodies ran 10-17 % faster in chunks of at most 16,384
# than 8,192 (H200, sessions 25 and 27: buckets16k_*_warp_h200.json), at 4.2 GiB of GPU memory.
# Up to 32,768 (every 2,048 above 16,384): the 80-run study's navigation round (40 runs, its 19-hinge
# group 22,890 episodes) ran 8 % faster as one chunk of 24,576 than as 16,384 + 6,656, in both
# orders (H100, session 33: study_round_navigation40_*_warp_h100.json).
WARP_BUCKETS = (32, 64, 128, 256, 512, 768, 1024, 1536, 2048, *range(2560, 8193, 512), *range(9216, 16385, 1024),
                *range(18432, 32769, 2048))
DEFAULT_GPU_MERGE_BELOW = 1024
# A large call's groups beside its largest are chains of their own: in the 80-run study's navigation
# round (30,000 episodes), groups of 2,610 and 2,130 episodes took 8.0 and 5.8 s (1.0 and 0.73 ms a
# step) beside the 19-hinge chunk's 22,890 in 34 s (4.25 ms a step; H100, session 33:
# study_round_navigation40_*_warp_h100.json). So the merge threshold is also at least this share of
# the call's episodes, as the offload budget is (DEFAULT_GPU_CPU_GROUP_SHARE). With it (threshold 3,000)
# their bodies joined that chunk, and the round ran in 38.9 against 48.4 s, rotation's in 38.7 against
# 48.6 (H100, session 34: merge_*_round40_*warp_h100.json). Below 10,240 episodes it stays 1,024.
DEFAULT_GPU_MERGE_SHARE = 0.1
# (max_hinges, slack) of the default template library per backend. A GPU compiles each program in
# 15-60 s and runs small groups latency-bound (H100: >= 0.9 ms a step), so it wants few, large
# templates (12 in all; one generation of 25 drifted bodies needs 1-3 programs); a CPU is
# throughput-bound and pays padding in full, so it gets many tight ones (93; 13-14 per generation).
GPU_LIBRARY = (20, 10.0)
CPU_LIBRARY = (12, 0.34)
# MJX implementations: "jax" (MJX's JAX pipeline, any backend) and "warp" (MuJoCo Warp through MJX,
# CUDA or CPU; needs warp-lang).
IMPLS = ("jax", "warp")
# Bodies whose MJCF, template fit and placement an engine keeps (LRU): a sweep's learning rounds reuse
# every newborn's ten times, but a long run meets tens of thousands of bodies.
BODY_CACHE = 8192
# MuJoCo Warp ignores max_contact_points: an episode with more contacts than its data has room for
# is dropped (scored -inf), so its room is the worst case. Without self-collision that is
# MAX_FLOOR_CONTACTS: MuJoCo's box-plane test returns up to 4 contacts, and a body of 10 modules has
# at most 1 + 9 * 3 boxes (a hinge is 3). Flat 9-hinge bodies reach 84 (sweep80, H200). With
# self-collision, WARP_CONTACTS, an allowance (overflow is still detected, counted and warned of).
MAX_FLOOR_CONTACTS = 4 * (1 + 3 * MAX_NON_CORE_MODULES)
WARP_CONTACTS = 128
# A call runs its template groups one after another, each a latency-bound chain on a GPU: a group of one
# or two bodies costs about as much as one of hundreds (H100, one paper round: 24 bodies 6.7 s, 1 body
# 5.0 s; benchmarks/results/round_split_rotation_warp_h100.json). Groups of fewer than this many bodies
# run on C MuJoCo in worker processes instead, while the GPU runs the rest (`Engine.cpu_below`).
DEFAULT_GPU_CPU_BELOW = 4
# A group of several bodies is a chain of its own as well: in a 16-run sweep's navigation round, 8
# depth-10 bodies (240 episodes) took 45 s of 165 s after the 248 others' 119 s
# (sweep16_gen0_navigation_first_warp_h100.json), and in a rotation sweep's generation 1, 12 bodies
# (360 episodes) 7 s of 20 s (sweep8_rotation_gen01_warp_h100.json; H100). On C MuJoCo, 15 workers
# (16 cores) run 512 episodes in about 35 episode times (a 9-hinge body: about 1 s for 60 s of
# navigation, 0.13-0.19 s for 30 s of rotation; timed on one core), about what the GPU's chain of
# the largest group takes at its fastest, and they run beside it. A count of episodes, not of
# workers, so that a run takes the same path (and gets the same results) on any core count.
# 512 until session 30. A study-sized navigation round (24 runs, 18,000 episodes) ran in 34.7 s at
# 1,536 against 43.7 s at 512, the host's 1,380 episodes finishing at 23 s
# (offload_navigation_round24_warp_h100.json); benchmarks/host_cost.py had put it at -15 to -21 %.
DEFAULT_GPU_CPU_GROUP_EPISODES = 1536
# A large round's chain of the largest group grows with the round, and so does the host's room beside
# it: the budget is also at least this share of the call's episodes. 15 workers run an episode about
# 10x as slowly as a round's GPU throughput (H100: 16.7 against 1.6 ms per 4-s navigation episode), so
# the host keeps up with about a tenth; at 40 runs (30,000 episodes) that takes the 20-hinge group of
# 2,010 beside the small ones (host_cost_navigation_40_share_cpu.json), as 1,536 does at 24 runs.
DEFAULT_GPU_CPU_GROUP_SHARE = 0.1
# Physics steps per MuJoCo Warp FFI call (`warp_steps`; a tick's steps go in calls of at most this
# many). Each call costs a host callback; MJXEVO_WARP_STEPS_PER_CALL overrides it for benchmarks.
WARP_STEPS_PER_CALL = 1


def _at_least_share(base: int, share: float, episodes: int) -> int:
    """`base`, or `share` of a call's `episodes` if that is more; 0 where `base` is 0 (the rule off).
    The merge threshold and the offload budget both grow with the call this way."""
    return 0 if base == 0 else max(base, math.floor(share * episodes))


def warp_contacts(physics: Physics) -> int:
    """Contacts that MuJoCo Warp's data has room for per episode (see MAX_FLOOR_CONTACTS)."""
    return max(WARP_CONTACTS, MAX_FLOOR_CONTACTS) if physics.self_collision else MAX_FLOOR_CONTACTS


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


def template_groups(templates: Sequence[int], counts: Sequence[int]) -> dict[int, list[tuple[int, int]]]:
    """Each template's episodes, as (body, parameter row) pairs in body order: body i has counts[i]
    episodes on templates[i]. One group is one program chain (`Engine.evaluate`, `Engine.offloaded`)."""
    groups: dict[int, list[tuple[int, int]]] = {}
    for i, (t, n) in enumerate(zip(templates, counts)):
        groups.setdefault(int(t), []).extend((i, j) for j in range(n))
    return groups


@dataclasses.dataclass
class EngineStats:
    compile_s: float = 0.0
    run_s: float = 0.0
    place_s: float = 0.0
    episodes: int = 0
    padded_episodes: int = 0
    physics_steps: int = 0
    sim_seconds: float = 0.0
    nonfinite: int = 0  # episodes scored -inf: non-finite state, or (MuJoCo Warp) dropped contacts
    dropped: int = 0  # of those, episodes whose MuJoCo Warp physics dropped contacts or constraint rows
    programs: int = 0
    cpu_episodes: int = 0  # of `episodes`, those run on C MuJoCo (Engine.offloaded: cpu_below, cpu_group_episodes)
    cpu_s: float = 0.0  # per call with such episodes, from their start until the last of them finished
    traces_built: int = 0  # rollouts traced, once per (template, task, duration) for any bucket
    traces_loaded: int = 0  # rollout traces loaded from the cache instead

    def count(self, fitness: np.ndarray, padded: int, steps_each: int, duration: float) -> None:
        """Count the episodes whose fitness this is, run in `padded` slots, each `steps_each` physics
        steps and `duration` simulated seconds."""
        n = len(fitness)
        self.episodes += n
        self.padded_episodes += padded
        self.nonfinite += int(np.sum(~np.isfinite(fitness)))
        self.physics_steps += n * steps_each
        self.sim_seconds += n * duration


@dataclasses.dataclass(frozen=True)
class EngineResult:
    """Per body: fitness (n_i,) with -inf for non-finite episodes, and 5 Hz samples (n_i, S, 7) =
    free-joint qpos (x, y, z, qw, qx, qy, qz). `on_cpu`: the bodies (indices, ascending) that
    `Engine` sent to C MuJoCo beside its programs (`Engine.offloaded`), e.g. to leave them out of an
    engine-vs-C comparison; always () from CpuEngine, which has no programs."""

    fitness: list[np.ndarray]
    samples: list[np.ndarray]
    on_cpu: tuple[int, ...] = ()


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


def _setup_warp(cache: Path | None) -> None:
    """Check that MuJoCo Warp can be used, and keep its compiled kernels next to JAX's cache."""
    try:
        import warp as wp
    except ImportError as e:
        raise ImportError("engine impl 'warp' needs warp-lang (pip install 'mjxevo[warp]')") from e
    if cache is not None:  # read when Warp initialises (its first kernel launch)
        wp.config.kernel_cache_dir = str(cache / "warp")
    wp.config.quiet = True
    count_external_streams(wp.Stream)


def count_external_streams(stream_cls: type) -> None:
    """Workaround for warp-lang 1.18's JAX FFI: each `wp.Stream(cuda_stream=h)` wrapper of JAX's
    stream registers h in one native table (keyed by the handle) and its `__del__` erases h, so an
    older wrapper collected late (cyclic GC, on any thread) after a newer one registered h makes the
    next graph capture on h fail with "Warp error: unknown stream" (seen on an H200 when Warp's
    kernels came from a warm cache). Wrappers are counted per handle, the count is raised before the
    native register and changed under a lock, and only the last wrapper unregisters. Idempotent."""
    if getattr(stream_cls, "_mjxevo_counted", False):
        return
    counts: dict[int, int] = {}
    lock = threading.RLock()  # re-entrant: GC may run an old wrapper's __del__ inside a new __init__
    init, delete = stream_cls.__init__, stream_cls.__del__

    @functools.wraps(init)
    def __init__(self, *args, **kwargs):
        handle = kwargs.get("cuda_stream")
        if not handle:  # streams Warp owns, and the null stream, which Warp never registers
            return init(self, *args, **kwargs)
        key = int(handle)
        with lock:
            counts[key] = counts.get(key, 0) + 1
            try:
                init(self, *args, **kwargs)
            except BaseException:
                _release(key)
                self.cuda_stream = None  # Warp's __del__ then leaves the handle to the other wrappers
                raise
            self._mjxevo_key = key

    def _release(key: int) -> bool:
        """Drop one wrapper of `key`; True when it was the last."""
        counts[key] -= 1
        if counts[key] > 0:
            return False
        del counts[key]
        return True

    @functools.wraps(delete)
    def __del__(self):
        key = self.__dict__.pop("_mjxevo_key", None)
        if key is None:
            return delete(self)
        with lock:
            if _release(key):
                delete(self)

    stream_cls.__init__, stream_cls.__del__ = __init__, __del__
    stream_cls._mjxevo_counted = True


def _sequential() -> bool:
    # On CPU, episodes run one after another inside the program: vmapped, MJX's batched Cholesky
    # factorisations (jaxlib 0.10 LAPACK kernels) split themselves over XLA's intra-op pool and, when
    # several run at once, wait on each other forever (0 % CPU). Sequential costs ~14 % on 2 cores
    # (batch 32); GPUs keep vmap.
    return jax.default_backend() == "cpu"


@functools.cache
def _source_digest() -> str:
    """Digest of mjxevo's source: a traced program is only reused by the code that traced it."""
    h = hashlib.sha256()
    for f in sorted(Path(__file__).resolve().parents[1].rglob("*.py")):
        h.update(f.read_bytes())
    return h.hexdigest()


def _load_exported(path: Path | None):
    if path is None or not path.exists():
        return None
    try:
        return jax.export.deserialize(bytearray(path.read_bytes()))
    except Exception as e:  # a corrupt or foreign file: trace again (and overwrite it)
        warnings.warn(f"mjxevo: ignoring unreadable cached program {path}: {e}", stacklevel=3)
        return None


def _export(fn, treedef, specs, path: Path | None):
    """Trace `fn` once as a `jax.export.Exported` over the batch's leaves (`specs`, shapes that may be
    symbolic) and store it (atomically) at `path`; None when it cannot be exported."""
    try:
        exported = jax.export.export(jax.jit(lambda *xs: fn(jax.tree.unflatten(treedef, xs))))(*specs)
    except Exception as e:  # e.g. a custom call jax.export does not accept
        warnings.warn(f"mjxevo: rollout not exportable, tracing it per bucket and process ({type(e).__name__}: {e})", stacklevel=3)
        return None
    if path is not None:
        try:
            blob = exported.serialize()
        except Exception as e:
            warnings.warn(f"mjxevo: cannot store traced programs ({type(e).__name__}: {e})", stacklevel=3)
            return exported
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}.{id(blob)}")
        tmp.write_bytes(blob)
        tmp.replace(path)
    return exported


class Engine:
    def __init__(
        self,
        physics: Physics = REFERENCE_PHYSICS,
        semantics: Semantics | None = None,
        library: TemplateLibrary | None = None,
        buckets: Sequence[int] | None = None,
        cache_dir: str | Path | None | bool = None,
        verbose: bool = False,
        compile_threads: int | None = None,
        merge_below: int | None = None,
        merge_share: float | None = None,
        impl: str = "jax",
        warp_steps_per_call: int | None = None,
        cpu_below: int | None = None,
        cpu_workers: int | None = None,
        cpu_group_episodes: int | None = None,
        cpu_group_share: float | None = None,
    ):
        if impl not in IMPLS:
            raise ValueError(f"engine impl must be one of {IMPLS}, got {impl!r}")
        if warp_steps_per_call is None:
            warp_steps_per_call = int(os.environ.get("MJXEVO_WARP_STEPS_PER_CALL", WARP_STEPS_PER_CALL))
        if warp_steps_per_call < 1:
            raise ValueError(f"warp_steps_per_call must be >= 1, got {warp_steps_per_call}")
        self.warp_steps_per_call = warp_steps_per_call
        # Warp rollouts scan each run of equal ticks on its own (rollout.scan_plan); 0 = benchmarking knob
        self.warp_tick_runs = impl == "warp" and os.environ.get("MJXEVO_WARP_TICK_RUNS", "1") != "0"
        cache = None if cache_dir is False else default_cache_dir() if cache_dir in (None, True) else Path(cache_dir)
        if impl == "warp":
            _setup_warp(cache)
        self.impl = impl
        self.physics = physics
        self.semantics = semantics if semantics is not None else make_semantics("reference")
        self.library = library if library is not None else default_library()
        self.buckets = tuple(sorted(buckets if buckets is not None else WARP_BUCKETS if impl == "warp" else DEFAULT_BUCKETS))
        if cache is not None:
            enable_compilation_cache(cache)
        self._export_dir = cache
        self.verbose = verbose
        self.compile_threads = compile_threads or max(1, (os.cpu_count() or 2) // 2)
        on_cpu_backend = jax.default_backend() == "cpu"
        # Merging small groups into shared templates pays on GPUs (latency-bound at small batches),
        # not on CPUs (throughput-bound: padding costs in proportion).
        self.merge_below = merge_below if merge_below is not None else (0 if on_cpu_backend else DEFAULT_GPU_MERGE_BELOW)
        self.merge_share = (float(merge_share) if merge_share is not None
                            else 0.0 if on_cpu_backend else DEFAULT_GPU_MERGE_SHARE)
        if self.merge_below < 0 or not 0.0 <= self.merge_share <= 1.0:
            raise ValueError(f"merge_below must be >= 0 and merge_share between 0 and 1, got {self.merge_below} and {self.merge_share}")
        self.cpu_below = cpu_below if cpu_below is not None else (0 if on_cpu_backend else DEFAULT_GPU_CPU_BELOW)
        self.cpu_group_episodes = (cpu_group_episodes if cpu_group_episodes is not None
                                   else 0 if on_cpu_backend else DEFAULT_GPU_CPU_GROUP_EPISODES)
        self.cpu_group_share = (float(cpu_group_share) if cpu_group_share is not None
                                else 0.0 if on_cpu_backend else DEFAULT_GPU_CPU_GROUP_SHARE)
        if self.cpu_below < 0 or self.cpu_group_episodes < 0:
            raise ValueError(f"cpu_below and cpu_group_episodes must be >= 0, got {self.cpu_below} and {self.cpu_group_episodes}")
        if not 0.0 <= self.cpu_group_share <= 1.0:
            raise ValueError(f"cpu_group_share must be between 0 and 1, got {self.cpu_group_share}")
        self.cpu_workers = cpu_workers or cpu_pool.default_workers(spare=1)  # one core stays with this process's host loop
        self._cpu_pool = None
        self.stats = EngineStats()
        self._c_models: dict[int, mujoco.MjModel] = {}
        self._mjx_models: dict[int, mjx.Model] = {}
        self._programs: dict[tuple, object] = {}
        self._warmed: set[int] = set()  # templates whose MuJoCo Warp kernels are loaded
        self._warned_dropped = False
        self._traced: dict[tuple, object] = {}
        self._compiled: dict[tuple, jax.stages.Compiled] = {}  # per program key, for `hlo_texts`
        self._xml = functools.lru_cache(BODY_CACHE)(lambda body: mjcf(body, self.semantics, self.physics))
        self._place = functools.lru_cache(BODY_CACHE)(lambda body, template: place(
            body, self.library, _LazyModels(self), self.semantics, self.physics, xml=self.mjcf(body), template=template))
        self._fits = functools.lru_cache(BODY_CACHE)(lambda body: self.library.fitting(*node_boxes(body)[::2]))

    # --- templates and placement -----------------------------------------------------------------
    def template_model(self, index: int) -> mujoco.MjModel:
        if index not in self._c_models:
            xml = template_mjcf(self.library.templates[index], self.semantics, self.physics)
            self._c_models[index] = mujoco.MjModel.from_xml_string(xml)
        return self._c_models[index]

    def _mjx_model(self, index: int) -> mjx.Model:
        if index not in self._mjx_models:
            kw = {}
            if self.impl == "warp" and os.environ.get("MJXEVO_WARP_GRAPH_MODE"):  # benchmarking knob, see README
                import warp as wp

                kw["graph_mode"] = getattr(wp.JaxCallableGraphMode, os.environ["MJXEVO_WARP_GRAPH_MODE"])
            m = mjx.put_model(self.template_model(index), impl=self.impl, **kw)
            if self.impl == "warp":  # report dropped contacts/rows only: 4 Newton iterations often hit their cap
                m = m.replace(opt=m.opt.replace(_impl=m.opt._impl.replace(warn_overflow=WARP_DROPPED)))
                if os.environ.get("MJXEVO_WARP_GRAPH_CONDITIONAL"):  # benchmarking knob: 0 = fixed solver iterations, no
                    # CUDA conditional nodes (XLA's command buffers cannot take a Warp graph that has them)
                    cond = bool(int(os.environ["MJXEVO_WARP_GRAPH_CONDITIONAL"]))
                    m = m.replace(opt=m.opt.replace(_impl=m.opt._impl.replace(graph_conditional=cond)))
            self._mjx_models[index] = m
        return self._mjx_models[index]

    def mjcf(self, body: Body) -> str:
        """The body's MJCF under this engine's semantics and physics (cached)."""
        return self._xml(body)

    def placement(self, body: Body, template: int | None = None) -> Placement:
        """The body in template `template` (default: the smallest that holds it)."""
        return self._place(body, self.fitting(body)[0] if template is None else template)

    def fitting(self, body: Body) -> list[int]:
        """Templates that hold the body, smallest first."""
        return self._fits(body)

    def assign(self, bodies: Sequence[Body], episodes: Sequence[int]) -> list[int]:
        """Template per body for one call (`templates.merge_groups` at `merge_threshold`; a group's
        bodies move apart only if those that stay are fewer than `cpu_below`, and so go to C MuJoCo)."""
        fits = [self.fitting(b) for b in bodies]
        return merge_groups(fits, episodes, self.merge_threshold(sum(episodes)), self.library.size_key,
                            rest_below=max(1, self.cpu_below))

    def merge_threshold(self, episodes: int) -> int:
        """The group size below which `assign` merges, for a call of `episodes`: `merge_below`, or
        `merge_share` of them if that is more. 0 `merge_below` keeps every body in its smallest
        template whatever the share."""
        return _at_least_share(self.merge_below, self.merge_share, episodes)

    # --- programs ---------------------------------------------------------------------------------
    def hlo_texts(self) -> dict[tuple, str]:
        """Optimised HLO of every program compiled so far, by (template, bucket, task, duration);
        for profiling (kernel -> op name)."""
        return {key: c.as_text() for key, c in self._compiled.items()}

    def _compile_missing(self, examples: dict[tuple, EpisodeBatch]) -> None:
        """Compile the programs not built yet. Each (template, task, duration) is traced once, with a
        symbolic episode count (`jax.export`), and loaded from the cache when a process traced it
        before; XLA then compiles it per bucket, several at once in parallel threads."""
        missing = [k for k in examples if k not in self._programs]
        if not missing:
            return
        t0 = time.perf_counter()  # building a new template's models is a one-off cost too
        for ti, *_ in missing:  # C and MJX template models are built on this thread
            self._mjx_model(ti)
        if self.impl == "warp":
            for ti in sorted({k[0] for k in missing} - self._warmed):
                self._warm_warp(ti, next(examples[k] for k in missing if k[0] == ti))
        traces = {}  # (template, task, duration) -> example batch of one of its missing programs
        for key in missing:
            if (key[0], *key[2:]) not in self._traced:
                traces.setdefault((key[0], *key[2:]), examples[key])
        workers = self.compile_threads
        loaded = {}
        with ThreadPoolExecutor(max(1, min(workers, len(traces)))) as pool:
            for tkey, (exported, from_cache) in zip(traces, pool.map(lambda kv: self._trace(*kv), traces.items())):
                self._traced[tkey] = exported
                loaded[tkey] = from_cache

        def build(key: tuple) -> tuple[tuple, object, jax.stages.Compiled, float]:
            t1 = time.perf_counter()
            exported = self._traced[(key[0], *key[2:])]
            if isinstance(exported, jax.export.Exported):
                try:
                    compiled = jax.jit(exported.call).lower(*jax.tree.leaves(examples[key])).compile()
                    return key, (lambda batch, c=compiled: c(*jax.tree.leaves(batch))), compiled, time.perf_counter() - t1
                except Exception as e:  # a backend that cannot specialise the symbolic trace
                    warnings.warn(f"mjxevo: traced program does not compile for {key[1]} episodes, tracing it directly "
                                  f"({type(e).__name__}: {e})", stacklevel=2)
                    exported = self._rollout(key[0], key[2], key[3])
            # not exportable: the plain function, traced for this bucket
            if self.impl == "warp":
                data0 = warp_data(self.template_model(key[0]), key[1], self._warp_contacts())
                compiled = jax.jit(exported).lower(examples[key], data0).compile()
                return key, (lambda batch, c=compiled, d=data0: c(batch, d)), compiled, time.perf_counter() - t1
            compiled = jax.jit(exported).lower(examples[key]).compile()
            return key, compiled, compiled, time.perf_counter() - t1

        with ThreadPoolExecutor(max(1, min(workers, len(missing)))) as pool:
            for key, program, compiled, dt in pool.map(build, missing):
                self._programs[key] = program
                self._compiled[key] = compiled
                self.stats.programs += 1
                if self.verbose:
                    ti, bucket, task, duration = key
                    how = "loaded traced program, compiled" if loaded.get((ti, task, duration)) else "compiled"
                    print(f"[mjxevo] {how} template {ti} ({self.library.templates[ti].num_hinges} hinges) x {bucket} episodes, {task} {duration:g} s: {dt:.1f} s", flush=True)
        self.stats.traces_loaded += sum(loaded.values())
        self.stats.traces_built += len(loaded) - sum(loaded.values())
        self.stats.compile_s += time.perf_counter() - t0

    def _trace(self, tkey: tuple, example: EpisodeBatch):
        """The rollout of (template, task, duration) as an `Exported` over any episode count, from the
        cache or traced now (and stored); the plain function when it cannot be exported."""
        ti, task, duration = tkey
        if self.impl == "warp":  # one FFI call a step: cheap to trace, and jax.export rejects it
            return self._rollout(ti, task, duration), False
        leaves, treedef = jax.tree.flatten(example)
        (episodes,) = jax.export.symbolic_shape("episodes")
        specs = [jax.ShapeDtypeStruct((episodes, *x.shape[1:]), x.dtype) for x in leaves]
        path = self._export_path(tkey, specs)
        exported = _load_exported(path)
        if exported is not None:
            return exported, True
        fn = self._rollout(ti, task, duration)
        exported = _export(fn, treedef, specs, path)
        return (exported if exported is not None else fn), False

    def _rollout(self, ti: int, task: str, duration: float):
        schedule = episode_schedule(duration, self.physics.timestep)
        return make_rollout(self._mjx_model(ti), schedule, task, self.semantics, self.library.templates[ti].num_hinges,
                            sequential=_sequential() and self.impl == "jax",
                            steps_per_call=self.warp_steps_per_call if self.impl == "warp" else 1,
                            by_tick_runs=self.warp_tick_runs)

    def _warp_contacts(self) -> int:
        return warp_contacts(self.physics)

    def _warm_warp(self, ti: int, example: EpisodeBatch) -> None:
        """Load (JIT-compile or read from Warp's kernel cache) the template's MuJoCo Warp kernels now,
        with one step of one episode, so that compile time is not counted as run time."""
        t = time.perf_counter()
        # One placed robot (the example's first episode), not the bare template: its parked geoms
        # overlap and, with self-collision, touch in over 1,000 places, overflowing the room and
        # printing Warp's warning. The room stays the rollouts' own, since some of Warp's solver
        # kernels are specialised on njmax.
        fields = {k: v[0] for k, v in example.fields.items()}
        m, d = placed(self._mjx_model(ti), warp_data(self.template_model(ti), 1, self._warp_contacts()), fields)
        jax.block_until_ready(jax.jit(mjx.step)(m, d))
        self._warmed.add(ti)
        if self.verbose:
            print(f"[mjxevo] MuJoCo Warp kernels of template {ti} loaded: {time.perf_counter() - t:.1f} s", flush=True)

    def _export_path(self, tkey: tuple, specs: list) -> Path | None:
        """Where the traced program of (template, task, duration) is cached: named by everything that
        shapes it."""
        if self._export_dir is None:
            return None
        ti, task, duration = tkey
        parts = [template_mjcf(self.library.templates[ti], self.semantics, self.physics), repr(self.physics), repr(self.semantics),
                 repr((task, duration, _sequential(), self.library.templates[ti].num_hinges)),
                 repr([(str(x.shape), str(x.dtype)) for x in specs]), jax.__version__, mujoco.__version__, jax.default_backend(),
                 _source_digest()]
        digest = hashlib.sha256("\n".join(parts).encode()).hexdigest()[:32]
        return self._export_dir / "mjxevo-programs" / f"rollout-{digest}.jaxexport"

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
        `templates` pins each body's template (default: `assign`) and keeps every body on the engine
        (no group goes to C MuJoCo, `offloaded`)."""
        check_task(task)
        params = check_params(bodies, params)
        duration = float(duration if duration is not None else self.semantics.duration(task))
        schedule = episode_schedule(duration, self.physics.timestep)
        t0 = time.perf_counter()
        if templates is not None and len(templates) != len(bodies):
            raise ValueError(f"got {len(bodies)} bodies but {len(templates)} templates")
        choice = list(templates) if templates is not None else self.assign(bodies, [len(p) for p in params])
        placements = [self.placement(b, t) for b, t in zip(bodies, choice)]
        self.stats.place_s += time.perf_counter() - t0
        groups = template_groups([pl.template for pl in placements], [len(p) for p in params])
        mats = []  # per body, (n_i, 2n, 2n) CPG maps
        for body, p in zip(bodies, params):
            net = cpg_network(body)
            mats.append(rk4_map(np.stack([weight_matrix(net, row) for row in p])) if len(p) else None)
        fitness = [np.empty(len(p)) for p in params]
        samples = [np.empty((len(p), schedule.num_samples, 7)) for p in params]
        # Bodies whose group runs on C MuJoCo; pinned templates keep every body on the engine.
        small = self.offloaded(groups) if templates is None else []
        on_cpu = sorted({i for ti in small for i, _ in groups.pop(ti)})
        work = []  # (program key, chunk of (body, row) pairs)
        cap = self.buckets[-1]
        for ti, episodes in sorted(groups.items()):
            for start in range(0, len(episodes), cap):
                chunk = episodes[start : start + cap]
                work.append(((ti, self.bucket(len(chunk)), task, duration), chunk))

        def batch(n: int) -> EpisodeBatch:
            (ti, bucket, *_), chunk = work[n]
            return self._batch(ti, chunk, bucket, placements, mats)

        def report(n: int) -> None:  # verbose: wait for program n, print when it finished
            nonlocal done
            jax.block_until_ready(outputs[n])
            now = time.perf_counter() - t1
            (ti, bucket, *_), chunk = work[n]
            print(f"[mjxevo] ran template {ti} x {bucket} episodes ({len(chunk)} real), {task} {duration:g} s: "
                  f"{now - done:.2f} s (done at {now:.2f} s)", flush=True)
            done = now

        first = {}  # missing program -> its first work item, whose batch is the compile example
        for n, (key, _) in enumerate(work):
            if key not in self._programs:
                first.setdefault(key, n)
        built = {n: batch(n) for n in first.values()}
        self._compile_missing({key: built[n] for key, n in first.items()})
        t1, t1_clock = time.perf_counter(), time.time()
        # MJX-JAX dispatch is asynchronous: each batch is built on the host while the device runs the
        # previous. (A MuJoCo Warp call returns only when its program has run: Warp's FFI callback
        # launches every step from the host.) Verbose timing on MJX-JAX waits for a program only once
        # the next is queued, so the device stays busy; each line is the time since the previous line
        # (the first: since the first call returned), host work included. On Warp each line follows its
        # own call, which has already held the host for the program's run.
        cpu_jobs = self._submit_cpu([bodies[i] for i in on_cpu], [params[i] for i in on_cpu], task, duration) if on_cpu else []
        lag = 0 if self.impl == "warp" else 1  # how many programs the verbose lines trail the calls
        try:
            outputs, done = [], 0.0
            for n, (key, _) in enumerate(work):
                outputs.append(self._programs[key](built.pop(n) if n in built else batch(n)))
                if n == 0 and lag:
                    done = time.perf_counter() - t1
                if self.verbose and n >= lag:
                    report(n - lag)
            if self.verbose and work and lag:
                report(len(work) - 1)
            outputs = [(np.asarray(f), np.asarray(s), np.asarray(x)) for f, s, x in outputs]
            cpu_finished, cpu_results = zip(*self._collect_cpu(cpu_jobs)) if cpu_jobs else ((), ())
        except BaseException:
            self._abandon_cpu(cpu_jobs)
            raise
        if on_cpu:
            for ((k, rows, _), _), r in zip(cpu_jobs, cpu_results):
                cpu_pool.fill(fitness, samples, on_cpu[k], rows, r)
            n_cpu = sum(len(params[i]) for i in on_cpu)
            cpu_s = max(cpu_finished) - t1_clock  # when the host's share finished: had it room to spare?
            if self.verbose:
                now = time.perf_counter() - t1
                print(f"[mjxevo] C MuJoCo ran {len(on_cpu)} bodies x {n_cpu} episodes, {task} {duration:g} s, "
                      f"beside the programs: finished at {cpu_s:.2f} s, collected at {now:.2f} s", flush=True)
            self.stats.cpu_episodes += n_cpu
            self.stats.cpu_s += cpu_s
            for i in on_cpu:
                self.stats.count(fitness[i], len(fitness[i]), schedule.num_steps, duration)
        self.stats.run_s += time.perf_counter() - t1
        for (key, chunk), (f, s, dropped) in zip(work, outputs):
            for k, (i, j) in enumerate(chunk):
                fitness[i][j] = f[k]
                samples[i][j] = s[k]
            self.stats.count(f[: len(chunk)], key[1], schedule.num_steps, duration)
            n_dropped = int(np.sum(dropped[: len(chunk)]))
            self.stats.dropped += n_dropped
            if n_dropped and not self._warned_dropped:
                self._warned_dropped = True
                warnings.warn(f"mjxevo: MuJoCo Warp dropped contacts or constraint rows in {n_dropped} "
                              f"episodes (scored -inf); raise engine.MAX_FLOOR_CONTACTS (WARP_CONTACTS with self-collision)", stacklevel=2)
        return EngineResult(fitness, samples, tuple(on_cpu))

    def offloaded(self, groups: dict[int, list[tuple[int, int]]]) -> list[int]:
        """The template groups (template -> its (body, row) episodes) that run on C MuJoCo: those of
        fewer than `cpu_below` bodies, always; then, of the rest, all but the one with the most
        episodes, smallest first, while all the episodes offloaded, the small groups' included,
        total at most `offload_budget` (so that the workers' share stays about one GPU chain's
        time unless the small groups alone exceed it). Depends only on the groups, so a run takes
        the same path on any machine."""
        small = [ti for ti, eps in groups.items() if len({i for i, _ in eps}) < self.cpu_below]
        rest = sorted((len(eps), ti) for ti, eps in groups.items() if ti not in small)
        total = sum(len(groups[ti]) for ti in small)
        budget = self.offload_budget(sum(len(eps) for eps in groups.values()))
        for n, ti in rest[:-1]:  # the last, with the most episodes (ties: the highest index), stays
            if total + n > budget:
                break
            total += n
            small.append(ti)
        return small

    def offload_budget(self, episodes: int) -> int:
        """How many of a call's `episodes` the groups beside the largest may send to C MuJoCo
        (`offloaded`): `cpu_group_episodes`, or `cpu_group_share` of them if that is more. 0
        `cpu_group_episodes` keeps those groups on the engine whatever the share, as before the share."""
        return _at_least_share(self.cpu_group_episodes, self.cpu_group_share, episodes)

    def _submit_cpu(self, bodies: Sequence[Body], params: Sequence[np.ndarray], task: str, duration: float) -> list:
        """Start the episodes of `bodies` on C MuJoCo worker processes (their exact models, no template);
        returns (job, future) pairs."""
        if self._cpu_pool is None:
            self._cpu_pool = cpu_pool.process_pool(self.cpu_workers)
        jobs = cpu_pool.episode_jobs(bodies, params, task, self.semantics, self.physics, duration, self.mjcf, self.cpu_workers)
        return [(j, self._cpu_pool.submit(cpu_pool.timed_episodes, j[2])) for j in jobs]

    def _collect_cpu(self, jobs: list) -> list:
        try:
            return [future.result() for _, future in jobs]
        except BrokenProcessPool as e:
            raise RuntimeError("mjxevo: a C MuJoCo worker process died (out of memory?); Engine(cpu_below=0, "
                               "cpu_group_episodes=0) keeps every body on the engine") from e

    def _abandon_cpu(self, jobs: list) -> None:
        """After an error: drop the call's pending C MuJoCo jobs, and a pool that broke."""
        for _, future in jobs:
            future.cancel()
        if jobs and any(f.done() and not f.cancelled() and isinstance(f.exception(), BrokenProcessPool) for _, f in jobs):
            self.close()

    def close(self) -> None:
        """Stop the C MuJoCo worker processes, if any were started (`offloaded`)."""
        if self._cpu_pool is not None:
            self._cpu_pool.shutdown(wait=False, cancel_futures=True)
            self._cpu_pool = None

    def __enter__(self) -> Engine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _batch(self, ti, chunk, bucket, placements, mats) -> EpisodeBatch:
        H = self.library.templates[ti].num_hinges
        n_act = self.template_model(ti).nu
        E = bucket
        rows = chunk + [chunk[0]] * (E - len(chunk))  # pad with copies; results discarded
        robots = sorted({i for i, _ in rows})
        slot = {i: k for k, i in enumerate(robots)}
        dtype = np.float64 if jax.config.jax_enable_x64 else np.float32
        # Gathered per episode on the host: eager device ops would compile anew for every robot count.
        index = np.asarray([slot[i] for i, _ in rows])
        fields = {
            k: jnp.asarray(np.stack([placements[i].fields[k] for i in robots]).astype(dtype)[index])
            for k in placements[robots[0]].fields
        }
        cpg = np.zeros((E, 2 * H, 2 * H))
        state = np.zeros((E, 2 * H))
        act = np.full((E, H), n_act, dtype=np.int32)
        joint = np.zeros((E, H), dtype=np.int32)
        mask = np.zeros((E, H), dtype=bool)
        rows_of: dict[int, list[int]] = {}  # robot -> its episodes in the batch
        for e, (i, _) in enumerate(rows):
            rows_of.setdefault(i, []).append(e)
        for i, es in rows_of.items():  # one robot's episodes at once: a chunk holds thousands of rows
            pl = placements[i]
            n = pl.num_dofs
            idx = np.concatenate([np.arange(n), H + np.arange(n)])
            es = np.asarray(es)
            cpg[np.ix_(es, idx, idx)] = mats[i][[rows[e][1] for e in es]]
            state[np.ix_(es, idx)] = self.semantics.cpg_initial_state
            act[es, :n] = pl.dof_actuator[:n]
            joint[es, :n] = pl.dof_joint[:n]
            mask[es, :n] = True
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
