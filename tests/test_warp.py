"""The engine on MuJoCo Warp (`Engine(impl="warp")`), run here on Warp's CPU device: it follows C
MuJoCo like the JAX implementation does (same tolerances as test_engine), and an episode whose contact
pool overflows is scored -inf and counted instead of silently losing contacts.
"""

import ctypes
import dataclasses

import numpy as np
import pytest

pytest.importorskip("warp")

from test_engine import ACCURATE, SEM, assert_matches_cpu_runner, flat_chain  # noqa: E402

from mjxevo.brain import cpg_network  # noqa: E402
from mjxevo.config import fast_physics  # noqa: E402
from mjxevo.sim import rollout  # noqa: E402
from mjxevo.sim.engine import Engine  # noqa: E402
from mjxevo.sim.rollout import scan_plan as plan_ticks  # noqa: E402
from mjxevo.sim.rollout import segments, tick_runs  # noqa: E402
from mjxevo.sim.templates import TemplateLibrary  # noqa: E402
from mjxevo.sim.timing import episode_schedule  # noqa: E402


@pytest.fixture(scope="module")
def warp_engine(tmp_path_factory):
    return Engine(physics=ACCURATE, semantics=SEM, library=TemplateLibrary.build(), buckets=(4,),
                  cache_dir=tmp_path_factory.mktemp("cache"), impl="warp")


def test_warp_engine_matches_cpu_runner(warp_engine, golden):
    res = assert_matches_cpu_runner(warp_engine, golden)
    assert warp_engine.stats.dropped == 0
    assert np.ptp(res.samples[0][0][:, 0]) > 1e-3  # the robot did move


def test_overflowing_contact_pool_scores_minus_inf(golden, tmp_path, monkeypatch):
    # Room for 1 contact per episode: a robot resting on 4+ box corners overflows it at once.
    monkeypatch.setattr(Engine, "_warp_contacts", lambda self: 1)
    eng = Engine(physics=ACCURATE, semantics=SEM, library=TemplateLibrary.build(), buckets=(4,), cache_dir=tmp_path, impl="warp")
    p = np.random.default_rng(2).normal(size=(2, cpg_network(golden).num_params))
    with pytest.warns(UserWarning, match="dropped contacts"):
        res = eng.evaluate([golden], [p], "rotation", duration=0.4)
    assert np.all(res.fitness[0] == -np.inf)
    assert eng.stats.dropped == 2 and eng.stats.nonfinite == 2


def test_unknown_impl_is_rejected():
    with pytest.raises(ValueError, match="engine impl must be one of"):
        Engine(impl="cuda", cache_dir=False)


def test_config_engine_mjx_warp_builds_a_warp_engine(tmp_path, monkeypatch):
    from pathlib import Path

    from mjxevo.config import load_experiment
    from mjxevo.evolve.run import make_engine

    monkeypatch.setenv("MJXEVO_CACHE_DIR", str(tmp_path))  # not the user's cache
    smoke = load_experiment(Path(__file__).resolve().parents[1] / "configs" / "smoke.yaml")
    warp_engine = make_engine(dataclasses.replace(smoke, engine="mjx-warp"), cpu_group_episodes=7)
    jax_engine = make_engine(dataclasses.replace(smoke, engine="mjx"))
    assert warp_engine.impl == "warp" and jax_engine.impl == "jax" and warp_engine.cpu_group_episodes == 7
    # Warp's finer buckets above 2,048: a sweep's 4,380 episodes pad to 4,608 slots, not 6,144
    assert (warp_engine.bucket(4380), jax_engine.bucket(4380)) == (4608, 6144)
    assert (warp_engine.bucket(2048), warp_engine.bucket(2049), warp_engine.bucket(8192)) == (2048, 2560, 8192)
    # and every 1,024 above 8,192, every 2,048 above 16,384, up to 32,768: a study round's big template
    # group (22,890 episodes at 40 runs) runs as one chunk
    assert (warp_engine.bucket(8193), warp_engine.bucket(16384), warp_engine.bucket(16385)) == (9216, 16384, 18432)
    assert (warp_engine.bucket(22890), warp_engine.buckets[-1]) == (24576, 32768)


def test_flat_body_with_more_contacts_than_the_jax_cap_is_not_dropped(tmp_path):
    """MuJoCo Warp ignores max_contact_points: a 9-hinge chain settling flat (84 contacts in C MuJoCo,
    test_engine) must fit the room each episode gets (64 contacts' worth dropped it)."""
    eng = Engine(physics=fast_physics("rotation"), semantics=SEM, library=TemplateLibrary.build(), buckets=(2,), cache_dir=tmp_path, impl="warp")
    body = flat_chain()
    p = np.random.default_rng(4).normal(size=(2, cpg_network(body).num_params))
    res = eng.evaluate([body], [p], "rotation", duration=1.0)
    assert eng.stats.dropped == 0
    assert np.all(np.isfinite(res.fitness[0]))


def test_kernel_warm_up_with_self_collision_does_not_overflow(tmp_path, capfd):
    """The warm-up step runs one placed robot: the bare template's parked geoms overlap in hundreds of
    places once self-collision is on (reference profile), more than an episode's room, and Warp
    printed an overflow warning that no episode caused (seen on an H100)."""
    import jax
    from mujoco import mjx

    from mjxevo.body import develop
    from mjxevo.body import genotype as G
    from mjxevo.brain.cpg import rk4_map, weight_matrix
    from mjxevo.sim.rollout import warp_data

    eng = Engine(library=TemplateLibrary.build(12, 0.34), buckets=(2,), cache_dir=tmp_path, impl="warp")
    assert eng.physics.self_collision and eng.physics.max_contact_points is None
    body = develop(G.random_drifted_genome(np.random.default_rng(2), G.innovation_database(), 20))
    ti = eng.fitting(body)[0]
    net = cpg_network(body)
    mats = [rk4_map(np.stack([weight_matrix(net, np.zeros(net.num_params))]))]
    example = eng._batch(ti, [(0, 0)], 2, [eng.placement(body, ti)], mats)
    capfd.readouterr()
    eng._warm_warp(ti, example)
    ctypes.CDLL(None).fflush(None)  # Warp's CPU kernels printf through C stdio's buffer
    assert "overflow" not in capfd.readouterr().out
    bare = jax.jit(mjx.step)(eng._mjx_model(ti), warp_data(eng.template_model(ti), 1, eng._warp_contacts()))
    assert int(bare._impl.overflow) != 0  # the bare template does overflow


def test_many_steps_per_ffi_call_give_the_same_episodes(golden, tmp_path):
    """A tick's physics steps in one MuJoCo Warp call (`warp_steps.steps`) are the same steps as one
    call each: bitwise the same fitness and samples, for ticks split into several calls and a rest."""
    p = np.random.default_rng(5).normal(size=(2, cpg_network(golden).num_params))
    phys = dataclasses.replace(fast_physics("rotation"), timestep=0.02)  # 10 steps a tick: few steps
    out = {}
    for k in (1, 4, 100):
        eng = Engine(physics=phys, semantics=SEM, library=TemplateLibrary.build(), buckets=(2,), cache_dir=tmp_path,
                     impl="warp", warp_steps_per_call=k)
        out[k] = eng.evaluate([golden], [p], "navigation", duration=1.0)
    assert np.ptp(out[1].samples[0][0][:, 0]) > 1e-4  # the robot did move
    for k in (4, 100):
        np.testing.assert_array_equal(out[k].fitness[0], out[1].fitness[0])
        np.testing.assert_array_equal(out[k].samples[0], out[1].samples[0])


def test_ticks_by_runs_give_the_same_episodes(golden, tmp_path, monkeypatch):
    """MuJoCo Warp scans each run of equal-length ticks on its own (rollout.tick_runs): bitwise the same
    episodes as one scan that steps every tick to the longest and discards the extra steps."""
    p = np.random.default_rng(6).normal(size=(2, cpg_network(golden).num_params))
    phys = dataclasses.replace(fast_physics("rotation"), timestep=0.03)  # ticks of 7, 7, 6 and 7 steps
    assert len({n for _, _, n in tick_runs(segments(episode_schedule(1.0, 0.03)))}) == 2
    plans = []  # the scans each traced rollout used: the flag must reach make_rollout
    monkeypatch.setattr(rollout, "scan_plan", lambda *a: plans.append(plan_ticks(*a)) or plans[-1])
    out = {}
    for flag in ("0", "1"):
        monkeypatch.setenv("MJXEVO_WARP_TICK_RUNS", flag)
        eng = Engine(physics=phys, semantics=SEM, library=TemplateLibrary.build(), buckets=(2,), cache_dir=tmp_path, impl="warp")
        out[flag] = eng.evaluate([golden], [p], "navigation", duration=1.0)
    assert [len(x) for x in plans] == [1, 3]
    assert np.ptp(out["1"].samples[0][0][:, 0]) > 1e-4  # the robot did move
    np.testing.assert_array_equal(out["1"].fitness[0], out["0"].fitness[0])
    np.testing.assert_array_equal(out["1"].samples[0], out["0"].samples[0])


def test_warp_steps_per_call_must_be_positive():
    with pytest.raises(ValueError, match="warp_steps_per_call must be >= 1"):
        Engine(impl="warp", cache_dir=False, warp_steps_per_call=0)
