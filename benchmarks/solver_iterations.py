"""Newton iterations a physics step takes in C MuJoCo, per episode and as the most over a batch.

    python benchmarks/solver_iterations.py --task navigation --physics implicit05ms_floor implicit05ms_floor_it10 \
        --episodes 48 --duration 4 --out iters.json

On a GPU, MuJoCo Warp runs the solver as one conditional CUDA-graph loop for the whole batch
(`wp.capture_while`): a step costs as many solver iterations as its slowest episode needs, up to
`physics.iterations`. The per-step maximum over a batch of C MuJoCo episodes estimates that count
(float64 here, float32 there, so only roughly), and with `benchmarks/warp_launches.py`'s counts for
the task (its 19-hinge template) the graph nodes a step: outside + per_iteration * iterations + memory operations.

The episodes are the fidelity study's first pairs (`fidelity.make_pairs`, same seed), simulated by the
CPU runner, whose mj_step is wrapped to step one step at a time and read `solver_niter` after each
(under RK4, its last stage's).

`--impl warp-cpu` steps the same episodes on MuJoCo Warp instead (float32, Warp's CPU device, one world
an episode; about 10 ms a step here): the CPU runner's controller and schedule drive it, its state is
copied back into the runner's MjData between calls (`get_data_into`), and the clock is kept in float64
as C MuJoCo adds it, so the runner's time checks hold. A non-finite Warp state counts as MuJoCo's
bad-state reset (the episode is then left out of the summary, as a reset C episode is).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing
import sys
from pathlib import Path
from unittest import mock

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from fidelity import make_pairs  # noqa: E402
from provenance import provenance, write_json  # noqa: E402

from mjxevo.body import develop  # noqa: E402
from mjxevo.body import genotype as G  # noqa: E402
from mjxevo.config import PHYSICS_PRESETS, Physics, semantics  # noqa: E402
from mjxevo.sim import cpu  # noqa: E402
from mjxevo.sim.engine import warp_contacts  # noqa: E402
from mjxevo.sim.rollout import warp_njmax  # noqa: E402
from mjxevo.sim.timing import episode_schedule  # noqa: E402

RESULTS = Path(__file__).parent / "results"
LAUNCH_TEMPLATE = 1  # the GPU library's 19-hinge template, the paper run's largest group


def _launches(task: str) -> tuple[Path, dict | None]:
    """warp_launches.py's counts for the task's LAUNCH_TEMPLATE, where that result exists."""
    path = RESULTS / f"warp_launches_{task}_cpu.json"
    rows = json.loads(path.read_text())["rows"] if path.is_file() else []
    return path, next((r for r in rows if r["template"] == LAUNCH_TEMPLATE), None)


def _histogram(x: np.ndarray) -> dict[int, int]:
    return {int(k): int(v) for k, v in zip(*np.unique(x, return_counts=True))}


class _CountingMujoco:
    """The `mujoco` module as the CPU runner sees it, with mj_step stepping one step at a time and
    recording each step's solver iterations."""

    def __init__(self, seen: list[int]) -> None:
        self.seen = seen

    def __getattr__(self, name: str):
        return getattr(mujoco, name)

    def mj_step(self, m: mujoco.MjModel, d: mujoco.MjData, nstep: int = 1) -> None:
        for _ in range(nstep):
            mujoco.mj_step(m, d)
            self.seen.append(int(d.solver_niter[0]))


class _WarpMujoco(_CountingMujoco):
    """The same, stepping each episode's MjData on MuJoCo Warp (one world, Warp's CPU device)."""

    def __init__(self, seen: list[int], physics: Physics) -> None:
        super().__init__(seen)
        import warp as wp
        from mujoco.mjx.third_party import mujoco_warp as mjw

        wp.config.quiet = True
        self.wp, self.mjw, self.physics, self.warp = wp, mjw, physics, None

    def mj_step(self, m: mujoco.MjModel, d: mujoco.MjData, nstep: int = 1) -> None:
        wp, mjw = self.wp, self.mjw
        with wp.ScopedDevice("cpu"):
            if self.warp is None:  # the engine's room for contacts and constraint rows
                contacts = warp_contacts(self.physics)
                self.warp = (mjw.put_model(m), mjw.put_data(m, d, nworld=1, nconmax=contacts, njmax=warp_njmax(m, contacts)),
                             float(d.time))
            wm, wd, t = self.warp
            wd.ctrl.assign(d.ctrl[None].astype(np.float32))
            for _ in range(nstep):
                mjw.step(wm, wd)
                t += m.opt.timestep  # float64, as mj_step adds it
                self.seen.append(int(wd.solver_niter.numpy()[0]))
            mjw.get_data_into(d, m, wd)
        d.time = t
        self.warp = (wm, wd, t)
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            mujoco.mj_resetData(m, d)  # as mj_step resets a bad state: clock 0, then the runner's bad-state warning
            d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number = 1
            self.warp = None  # the next call puts the reset state


def episode_iterations(text: str, params: np.ndarray, task: str, preset: str, duration: float | None,
                       impl: str = "c") -> np.ndarray:
    """Solver iterations of every physics step of one CPU episode, on C MuJoCo or (`warp-cpu`) MuJoCo Warp."""
    seen: list[int] = []
    physics = PHYSICS_PRESETS[preset]
    shim = _CountingMujoco(seen) if impl == "c" else _WarpMujoco(seen, physics)
    with mock.patch.object(cpu, "mujoco", shim):
        cpu.run_episode(develop(G.deserialize(text)), params, task, semantics("reference"), physics, duration=duration)
    return np.asarray(seen, dtype=np.int64)


def expected_batch_max(batch: np.ndarray, size: int, window: int = 1) -> float:
    """The per-step maximum a batch of `size` episodes would average, were its episodes drawn
    independently from `batch`'s (E, T) counts: E[max] = sum_k 1 - F(k)^size, F the empirical
    distribution of the counts over the E episodes and the steps of the step's window (consecutive
    blocks of `window` steps, one F each). It extrapolates a sample to a larger batch (a sweep round's chunks of
    8,192). One step's F has no tail past the sample's largest count, so with `window` 1 the estimate
    never exceeds the sample's own per-step maximum; pooling nearby steps gives F a tail, assuming
    a window's steps alike. `summarize` checks each window on the sample's own batch size."""
    top = int(batch.max())
    total = 0.0
    for a in range(0, batch.shape[1], window):
        part = batch[:, a:a + window]
        cdf = np.array([(part <= k).mean() for k in range(top)])
        total += part.shape[1] * float((1.0 - cdf ** size).sum())
    return total / batch.shape[1]


def summarize(per_episode: list[np.ndarray], steps: int, cap: int, launches: dict | None,
              batch_sizes: tuple[int, ...] = (), windows: tuple[int, ...] = (1,)) -> dict:
    """Statistics over the episodes that took exactly `steps` steps, so that their steps line up in
    time; one that diverged (shorter) or was reset (its re-run steps counted too) is left out."""
    kept = [x for x in per_episode if len(x) == steps]
    if not kept:
        raise ValueError(f"no episode took the schedule's {steps} steps: each diverged or was reset")
    batch = np.stack(kept)
    most = batch.max(axis=0)
    out = {
        "steps_per_episode": steps,
        "episodes_kept": len(kept),
        "episodes_left_out": len(per_episode) - len(kept),
        "mean": float(batch.mean()),
        "percentiles_50_90_99": np.percentile(batch, [50, 90, 99]).tolist(),
        "max": int(batch.max()),
        "histogram": _histogram(batch),
        "at_cap_fraction": float((batch >= cap).mean()),
        "batch_max_mean": float(most.mean()),
        "batch_max_percentiles_50_90_99": np.percentile(most, [50, 90, 99]).tolist(),
        "batch_max_histogram": _histogram(most),
    }
    if batch_sizes:
        # the check: the sample's own batch size from each half's draws, against the measured maximum
        half = len(kept) // 2
        out["batch_max_mean_extrapolated"] = {
            str(w): {"check": {"from_episodes": half, "size": len(kept), "measured": out["batch_max_mean"],
                               "halves": [expected_batch_max(b, len(kept), w) for b in (batch[:half], batch[half:2 * half])]},
                     **{str(n): expected_batch_max(batch, n, w) for n in batch_sizes}}
            for w in windows}
    if launches is not None:
        def nodes(iterations: float) -> float:
            return (launches["launches_outside_solver_loop"] + launches["memsets_and_copies_per_step"]
                    + launches["launches_per_solver_iteration"] * iterations)
        out["warp_nodes_per_step_estimate"] = nodes(out["batch_max_mean"])
        if batch_sizes:
            out["warp_nodes_per_step_estimate_extrapolated"] = {
                w: {n: nodes(v) for n, v in e.items() if n != "check"} for w, e in out["batch_max_mean_extrapolated"].items()}
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", choices=["navigation", "rotation"], default="navigation")
    p.add_argument("--physics", nargs="+", choices=sorted(PHYSICS_PRESETS), required=True)
    p.add_argument("--episodes", type=int, default=48, help="the batch: the fidelity study's first pairs")
    p.add_argument("--duration", type=float, default=4.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--impl", choices=["c", "warp-cpu"], default="c", help="C MuJoCo (float64) or MuJoCo Warp on Warp's CPU device (float32)")
    p.add_argument("--workers", type=int, default=1, help="processes, one episode each at a time")
    p.add_argument("--batch-sizes", type=int, nargs="*", default=[],
                   help="also extrapolate the per-step batch maximum to these batch sizes (expected_batch_max)")
    p.add_argument("--windows", type=int, nargs="+", default=[1], help="expected_batch_max's windows, in steps")
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    if a.episodes < 1 or not a.duration > 0 or a.workers < 1 or any(n < 1 for n in a.batch_sizes + a.windows):
        p.error("--episodes, --workers, --batch-sizes and --windows must be >= 1 and --duration > 0")
    launches_path, launches = _launches(a.task)
    pairs = make_pairs(a.episodes, a.seed)
    rows = []
    spawn = multiprocessing.get_context("spawn")
    with spawn.Pool(a.workers) if a.workers > 1 else contextlib.nullcontext() as pool:
        for preset in a.physics:
            physics = PHYSICS_PRESETS[preset]
            jobs = [(t, q, a.task, preset, a.duration, a.impl) for t, q in pairs]
            per = pool.starmap(episode_iterations, jobs) if pool else [episode_iterations(*j) for j in jobs]
            steps = episode_schedule(a.duration, physics.timestep).num_steps
            row = {"physics_preset": preset, "iterations_cap": physics.iterations, **summarize(per, steps, physics.iterations, launches, tuple(a.batch_sizes), tuple(a.windows))}
            rows.append(row)
            extra = "".join(f", window {w}: check {e['check']['halves'][0]:.2f}/{e['check']['halves'][1]:.2f}, "
                            + ", ".join(f"{n}: {v:.2f}" for n, v in e.items() if n != "check")
                            for w, e in row.get("batch_max_mean_extrapolated", {}).items())
            print(f"{preset}: mean {row['mean']:.2f}, batch max mean {row['batch_max_mean']:.2f}{extra}, at cap {row['at_cap_fraction']:.4f}", flush=True)
    write_json(a.out, {**provenance(), "impl": a.impl, "task": a.task, "episodes": a.episodes, "duration": a.duration, "seed": a.seed,
                       "warp_launches": f"{launches_path.relative_to(RESULTS.parent.parent)}, template {LAUNCH_TEMPLATE}" if launches else None,
                       "rows": rows})


if __name__ == "__main__":
    main()
