"""The batched MJX engine on CPU (issue 3, item 5): padding is inert, MJX agrees with C MuJoCo, and a
robot's result does not depend on what else is in its batch.

Tolerances: padded vs exact MJX are the same physics in float32, so trajectories agree to ~1e-5 over
2 s; MJX vs C MuJoCo (float32 vs float64, different solver internals) agree to 1 mm in position and
0.02 rad in hinge angle over 0.5 s of contact-rich motion.
"""

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from conftest import golden_body
from mjxevo.body import ModuleType as T
from mjxevo.body import Body, build_body
from mjxevo.brain import cpg_network
from mjxevo.config import FAST_CONTACT_CAP, Physics, fast_physics, semantics
from mjxevo.model import mjcf
from mjxevo.sim import hinge_trees as ht
from mjxevo.sim.cpu import run_episode
from mjxevo.sim import engine as engine_module
from mjxevo.sim.engine import MAX_FLOOR_CONTACTS, Engine
from mjxevo.sim.templates import TemplateLibrary, place, template_mjcf

PHYS = Physics(integrator="implicitfast", timestep=0.005, iterations=4, ls_iterations=4, self_collision=False)
# Engine tests compare with the CPU runner, so they use settings where MJX and C agree closely.
ACCURATE = Physics(integrator="implicitfast", timestep=0.002, iterations=20, ls_iterations=10, self_collision=False)
SEM = semantics("reference")


def _chain_body():
    # core -> front hinge -> brick -> hinge (rolled); plus a left brick on the core
    return build_body([(T.CORE, -1, -1, 0), (T.HINGE, 0, 0, 0), (T.BRICK, 1, 0, 0), (T.HINGE, 2, 0, 1), (T.BRICK, 0, 3, 0)])


@pytest.fixture(scope="module")
def library():
    return TemplateLibrary.build()


def _scan(model, qpos0, actuators, steps, nu, dt=PHYS.timestep):
    """MJX trajectory of qpos under sinusoidal position targets on the given actuators."""
    amps = jnp.array([0.9, -0.7, 0.5])[: len(actuators)]

    def step(d, i):
        ctrl = jnp.zeros(nu).at[jnp.asarray(actuators)].set(amps * jnp.sin(2 * jnp.pi * 0.8 * i * dt))
        d = mjx.step(model, d.replace(ctrl=ctrl))
        return d, d.qpos

    d0 = mjx.make_data(model).replace(qpos=jnp.asarray(qpos0, jnp.float32))
    return jax.jit(lambda d: jax.lax.scan(step, d, jnp.arange(steps))[1])(d0)


@pytest.mark.parametrize("make_body", [golden_body, _chain_body])
def test_padded_robot_moves_like_its_exact_model(library, make_body):
    body = make_body()
    tree, _ = ht.hinge_tree(body)
    ti = library.index(tree)
    tm = mujoco.MjModel.from_xml_string(template_mjcf(library.templates[ti], SEM, PHYS))
    models = {ti: tm}
    pl = place(body, library, models, SEM, PHYS)
    assert library.templates[ti].num_geoms > 1 + body.num_bricks + 3 * body.num_hinges  # really padded
    em = mujoco.MjModel.from_xml_string(mjcf(body, SEM, PHYS))
    steps = int(round(2.0 / PHYS.timestep))
    exact = _scan(mjx.put_model(em), em.qpos0, [2 * k for k in range(body.num_hinges)], steps, em.nu)
    padded_model = mjx.put_model(tm).tree_replace({k: jnp.asarray(v) for k, v in pl.fields.items()})
    padded = _scan(padded_model, pl.fields["qpos0"], pl.dof_actuator[: body.num_hinges].tolist(), steps, tm.nu)
    hinge_cols = 7 + (pl.dof_joint[: body.num_hinges] - 1)
    np.testing.assert_allclose(padded[:, :7], exact[:, :7], atol=2e-5)
    np.testing.assert_allclose(padded[:, hinge_cols], exact[:, 7:], atol=2e-5)
    assert float(jnp.max(jnp.abs(exact[-1, :2] - exact[0, :2]))) > 1e-3  # the robot did move
    unused = np.setdiff1d(np.arange(7, tm.nq), hinge_cols)
    assert np.all(np.abs(np.asarray(padded[:, unused])) < 1e-6)  # inert hinges stay put


def test_mjx_agrees_with_c_mujoco(golden):
    phys = ACCURATE
    for body in (golden, _chain_body()):
        m = mujoco.MjModel.from_xml_string(mjcf(body, SEM, phys))
        steps = int(round(0.5 / phys.timestep))
        acts = [2 * k for k in range(body.num_hinges)]
        traj = np.asarray(_scan(mjx.put_model(m), m.qpos0, acts, steps, m.nu, phys.timestep))
        d = mujoco.MjData(m)
        amps = np.array([0.9, -0.7, 0.5])[: len(acts)]
        ref = []
        for i in range(steps):
            d.ctrl[:] = 0
            d.ctrl[acts] = amps * np.sin(2 * np.pi * 0.8 * i * phys.timestep)
            mujoco.mj_step(m, d)
            ref.append(d.qpos.copy())
        ref = np.array(ref)
        np.testing.assert_allclose(traj[:, :3], ref[:, :3], atol=1e-3)
        np.testing.assert_allclose(traj[:, 7:], ref[:, 7:], atol=2e-2)


@pytest.fixture(scope="module")
def engine(library):
    return Engine(physics=ACCURATE, semantics=SEM, library=library, buckets=(8,), cache_dir=False)


def test_batch_composition_does_not_change_results(engine, golden):
    other = build_body([(T.CORE, -1, -1, 0), (T.HINGE, 0, 0, 0), (T.HINGE, 0, 2, 0), (T.HINGE, 0, 1, 1)])
    assert engine.placement(other).template == engine.placement(golden).template  # same program, other robot
    rng = np.random.default_rng(0)
    pg = rng.normal(size=(3, cpg_network(golden).num_params))
    po = rng.normal(size=(4, cpg_network(other).num_params))
    alone = engine.evaluate([golden], [pg], "rotation", duration=1.0)
    mixed = engine.evaluate([other, golden], [po, pg], "rotation", duration=1.0)
    np.testing.assert_array_equal(alone.fitness[0], mixed.fitness[1])
    np.testing.assert_array_equal(alone.samples[0], mixed.samples[1])
    assert alone.samples[0].shape == (3, 6, 7)
    assert not np.array_equal(mixed.fitness[0][:3], mixed.fitness[1])


def test_chunks_of_a_group_run_pipelined_with_the_same_results(engine, golden, capsys, monkeypatch):
    """More episodes than the largest bucket: the group runs as several programs, each batch built while
    the previous runs; every row equals its result in a call of its own, and verbose mode reports each
    program once."""
    p = np.random.default_rng(7).normal(size=(19, cpg_network(golden).num_params))  # buckets (8,): 8 + 8 + 3
    monkeypatch.setattr(engine, "verbose", True)
    whole = engine.evaluate([golden], [p], "rotation", duration=1.0)
    assert capsys.readouterr().out.count("[mjxevo] ran template") == 3
    # Each program's line: after the next program's call on MJX-JAX (asynchronous dispatch), right after
    # its own call on MuJoCo Warp (the call returns once the program has run).
    for key, program in list(engine._programs.items()):
        monkeypatch.setitem(engine._programs, key, lambda batch, f=program: (print("[call]"), f(batch))[1])
    for impl, order in (("jax", "C C R C R R"), ("warp", "C R C R C R")):
        monkeypatch.setattr(engine, "impl", impl)
        engine.evaluate([golden], [p], "rotation", duration=1.0)
        lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith(("[call]", "[mjxevo] ran"))]
        assert " ".join("C" if ln == "[call]" else "R" for ln in lines) == order, impl
        assert [ln.split("(")[1].split()[0] for ln in lines if ln[1] == "m"] == ["8", "8", "3"], impl  # real episodes, in order
    monkeypatch.setattr(engine, "verbose", False)
    for rows in (slice(0, 8), slice(8, 16), slice(16, 19)):
        alone = engine.evaluate([golden], [p[rows]], "rotation", duration=1.0)
        np.testing.assert_array_equal(whole.fitness[0][rows], alone.fitness[0])
        np.testing.assert_array_equal(whole.samples[0][rows], alone.samples[0])
    assert engine.mjcf(golden) is engine.mjcf(dataclasses.replace(golden))  # cached per body, by value


def test_batch_rows_are_each_episodes_robot_and_brain(golden):
    """`_batch` fills its CPG, state and DoF arrays per robot at once; check every row of a mixed,
    padded chunk against a per-episode construction: robot i's n DoFs (oscillator x, then y, each
    block H apart) hold its brain's map, the rest stays zero and inert."""
    from mjxevo.brain.cpg import rk4_map, weight_matrix

    engine = Engine(semantics=SEM, library=TemplateLibrary.build(*engine_module.GPU_LIBRARY), cache_dir=False)
    chain = flat_chain()  # 9 DoFs; golden has 3
    ti = next(t for t in engine.fitting(golden) if t in engine.fitting(chain))
    bodies = [golden, chain]
    rng = np.random.default_rng(3)
    mats = [rk4_map(np.stack([weight_matrix(cpg_network(b), rng.normal(size=cpg_network(b).num_params)) for _ in range(3)]))
            for b in bodies]
    placements = [engine.placement(b, ti) for b in bodies]
    chunk = [(1, 2), (0, 0), (1, 0), (0, 2), (1, 1)]
    batch = engine._batch(ti, chunk, 8, placements, mats)
    H = engine.library.templates[ti].num_hinges
    rows = chunk + [chunk[0]] * 3  # padded with copies of the first
    for e, (i, j) in enumerate(rows):
        pl, n = placements[i], placements[i].num_dofs
        idx = np.r_[0:n, H : H + n]
        cpg = np.zeros((2 * H, 2 * H))
        cpg[np.ix_(idx, idx)] = mats[i][j]
        np.testing.assert_allclose(np.asarray(batch.cpg_matrix[e]), cpg, rtol=1e-6, atol=1e-7)
        state = np.zeros(2 * H)
        state[idx] = engine.semantics.cpg_initial_state
        np.testing.assert_allclose(np.asarray(batch.cpg_state[e]), state)
        np.testing.assert_array_equal(np.asarray(batch.dof_mask[e]), np.arange(H) < n)
        np.testing.assert_array_equal(np.asarray(batch.dof_joint[e])[:n], pl.dof_joint[:n])
        np.testing.assert_array_equal(np.asarray(batch.dof_actuator[e])[:n], pl.dof_actuator[:n])
        np.testing.assert_allclose(np.asarray(batch.fields["geom_size"][e]), pl.fields["geom_size"].reshape(batch.fields["geom_size"].shape[1:]), rtol=1e-6)


def test_robot_moves_alike_in_any_template_that_holds_it(engine, golden):
    """What group merging relies on: a larger template changes a robot's result only by float32 noise."""
    fits = engine.fitting(golden)
    assert len(fits) > 1
    big = fits[-1]
    assert engine.library.size_key(big) > engine.library.size_key(fits[0])
    p = np.random.default_rng(5).normal(size=(3, cpg_network(golden).num_params))
    small = engine.evaluate([golden], [p], "rotation", duration=1.0)
    large = engine.evaluate([golden], [p], "rotation", duration=1.0, templates=[big])
    np.testing.assert_allclose(large.samples[0], small.samples[0], atol=2e-4)
    np.testing.assert_allclose(large.fitness[0], small.fitness[0], atol=1e-3)


def flat_chain() -> Body:
    """A 9-hinge chain off the core's left slot that settles flat: 28 boxes, the most a body has
    (a body of the sweep80 workload, benchmarks/results/sweep80_rotation_fast_warp_h200.json)."""
    rots = [0, 1, 1, 1, 0, 0, 0, 0, 0]
    return build_body([(T.CORE, -1, -1, 0)] + [(T.HINGE, i, 3 if i == 0 else 0, r) for i, r in enumerate(rots)])


def test_floor_contacts_stay_within_the_room_warp_gets():
    """engine.MAX_FLOOR_CONTACTS assumes at most 4 contacts per box and 28 boxes: C MuJoCo on the
    flattest body settling never exceeds either, and exceeds the JAX cap (so that cap is lossy here)."""
    body = flat_chain()
    m = mujoco.MjModel.from_xml_string(mjcf(body, SEM, fast_physics("rotation")))
    d = mujoco.MjData(m)
    assert m.ngeom - 1 == 1 + 3 * 9  # floor + the most boxes of a 10-module body
    most = 0
    for _ in range(250):  # 1 s
        mujoco.mj_step(m, d)
        geoms = d.contact.geom[: d.ncon].ravel()
        assert np.bincount(geoms[geoms > 0], minlength=m.ngeom).max(initial=0) <= 4
        most = max(most, d.ncon)
    assert FAST_CONTACT_CAP < most <= MAX_FLOOR_CONTACTS


def test_contact_cap_is_exact_while_it_does_not_bind(library, golden):
    """The fast profiles' `max_contact_points` keeps the deepest contacts: with more candidates than the
    cap but fewer active contacts, results equal the uncapped model's up to float32 order; a cap below
    the active count changes them (so the cap is really applied)."""
    fast = fast_physics("rotation")
    assert fast.max_contact_points == FAST_CONTACT_CAP
    p = np.random.default_rng(7).normal(size=(2, cpg_network(golden).num_params))
    out = {}
    for cap in (FAST_CONTACT_CAP, None, 2):
        eng = Engine(physics=dataclasses.replace(fast, max_contact_points=cap), semantics=SEM, library=library, buckets=(2,), cache_dir=False)
        if cap is None:
            assert 4 * library.templates[eng.placement(golden).template].num_geoms > FAST_CONTACT_CAP  # the cap drops rows
        out[cap] = eng.evaluate([golden], [p], "rotation", duration=1.0)
    # Capped, contacts are in depth order, uncapped in geom order, so the solver sums its rows in
    # another float32 order. Over an impact that difference grows: 4e-4 m after 1 s in one template,
    # 2.2e-3 m in the one the golden body takes since the library's sample changed with LinkTries; any
    # other change of row order (a cap of 36 or 100) moves episode 1 as much, while the fitness stays
    # within 6e-5. A binding cap of 2 moves the robot by centimetres (seen: 0.06 m, 4e-3 fitness).
    np.testing.assert_allclose(out[FAST_CONTACT_CAP].samples[0], out[None].samples[0], atol=5e-3)
    np.testing.assert_allclose(out[FAST_CONTACT_CAP].fitness[0], out[None].fitness[0], atol=1e-4)
    assert np.max(np.abs(out[2].samples[0] - out[None].samples[0])) > 1e-2


def test_traced_programs_are_cached_across_engines(library, golden, tmp_path):
    """A later engine (process) loads the traced program instead of tracing MJX again, with identical
    results; a damaged cache file is reported, traced anew and replaced."""
    p = np.random.default_rng(3).normal(size=(2, cpg_network(golden).num_params))

    def run():
        eng = Engine(physics=PHYS, semantics=SEM, library=library, buckets=(2, 4), cache_dir=tmp_path)
        return eng, eng.evaluate([golden], [p], "rotation", duration=0.6)

    first, r1 = run()
    files = list((tmp_path / "mjxevo-programs").glob("*.jaxexport"))
    assert (first.stats.programs, first.stats.traces_built, first.stats.traces_loaded, len(files)) == (1, 1, 0, 1)
    first.evaluate([golden], [np.concatenate([p, p[:1]])], "rotation", duration=0.6)  # 3 episodes: bucket 4
    assert (first.stats.programs, first.stats.traces_built) == (2, 1)  # one trace serves every bucket
    assert len(list((tmp_path / "mjxevo-programs").glob("*.jaxexport"))) == 1
    second, r2 = run()
    assert (second.stats.programs, second.stats.traces_built, second.stats.traces_loaded) == (1, 0, 1)
    np.testing.assert_array_equal(r2.fitness[0], r1.fitness[0])
    np.testing.assert_array_equal(r2.samples[0], r1.samples[0])
    files[0].write_bytes(b"not a program")
    with pytest.warns(UserWarning, match="unreadable cached program"):
        third, r3 = run()
    assert third.stats.traces_loaded == 0
    np.testing.assert_array_equal(r3.fitness[0], r1.fitness[0])
    assert run()[0].stats.traces_loaded == 1  # the file was rewritten


def test_unexportable_rollout_falls_back_to_direct_tracing(library, golden, monkeypatch):
    p = np.random.default_rng(4).normal(size=(2, cpg_network(golden).num_params))
    exported = Engine(physics=PHYS, semantics=SEM, library=library, buckets=(2,), cache_dir=False).evaluate([golden], [p], "rotation", duration=0.6)
    monkeypatch.setattr(engine_module, "_export", lambda *a: None)
    eng = Engine(physics=PHYS, semantics=SEM, library=library, buckets=(2,), cache_dir=False)
    direct = eng.evaluate([golden], [p], "rotation", duration=0.6)
    assert (eng.stats.programs, eng.stats.traces_loaded) == (1, 0)
    np.testing.assert_allclose(direct.samples[0], exported.samples[0], atol=1e-5)


def assert_matches_cpu_runner(engine, body):
    """The engine's 5 Hz samples and fitness against C MuJoCo's runner (5 mm, 0.02) on both tasks, 1 s."""
    p = np.random.default_rng(1).normal(size=(2, cpg_network(body).num_params))
    for task in ("rotation", "navigation"):
        res = engine.evaluate([body], [p], task, duration=1.0)
        assert res.on_cpu == ()  # the engine's program ran, not C MuJoCo
        for j in range(2):
            ep = run_episode(body, p[j], task, SEM, engine.physics, duration=1.0)
            assert res.samples[0][j].shape[0] == len(ep.times)
            np.testing.assert_allclose(res.samples[0][j][:, :3], ep.positions, atol=5e-3)
            assert abs(res.fitness[0][j] - ep.fitness) < 0.02
    return res


def test_engine_matches_cpu_runner_schedule_and_fitness(engine, golden):
    assert_matches_cpu_runner(engine, golden)
    # one optimised HLO module per compiled program, for benchmarks/profile_step.py
    texts = engine.hlo_texts()
    assert texts and all(key[0] in range(len(engine.library.templates)) and t.startswith("HloModule") and "op_name=" in t
                         for key, t in texts.items())


def test_nonfinite_episode_is_minus_inf_and_counted(engine, golden, monkeypatch):
    p = np.random.default_rng(2).normal(size=(3, cpg_network(golden).num_params))
    clean = engine.evaluate([golden], [p], "rotation", duration=1.0)
    make = engine._batch

    def poisoned(*args):  # episode 1 starts from a NaN pose: its physics is NaN throughout
        b = make(*args)
        return dataclasses.replace(b, fields={**b.fields, "qpos0": b.fields["qpos0"].at[1, 2].set(jnp.nan)})

    monkeypatch.setattr(engine, "_batch", poisoned)
    before = engine.stats.nonfinite
    res = engine.evaluate([golden], [p], "rotation", duration=1.0)
    assert res.fitness[0][1] == -np.inf
    assert engine.stats.nonfinite == before + 1
    np.testing.assert_array_equal(res.fitness[0][[0, 2]], clean.fitness[0][[0, 2]])


def test_huge_state_is_bad_as_c_mujoco_rules(library, golden, monkeypatch):
    """A float32 state can blow up and stay finite; the engine scores it -inf by C MuJoCo's rule (NaN
    or |x| > 1e10 in qpos, qvel or qacc: the CPU runner's divergence), which it checks here."""
    from mjxevo.sim import rollout
    from mjxevo.sim.rollout import state_is_bad

    m = mujoco.MjModel.from_xml_string(mjcf(golden, SEM, PHYS))
    d = mujoco.MjData(m)
    d.qpos[2] = 1e11
    mujoco.mj_step(m, d)
    assert d.warning[mujoco.mjtWarning.mjWARN_BADQPOS].number == 1  # C: bad, reset
    d0 = mjx.make_data(m)
    assert not bool(state_is_bad(d0))
    assert not bool(state_is_bad(d0.replace(qpos=d0.qpos.at[2].set(1e9), qvel=d0.qvel.at[0].set(-1e9))))
    for field, value in [("qpos", 1e11), ("qvel", -2e10), ("qacc", 1e11), ("qvel", np.nan), ("qpos", np.inf)]:
        bad = d0.replace(**{field: getattr(d0, field).at[1].set(value)})
        assert bool(state_is_bad(bad)), (field, value)
    # A finite state past 1e10 makes MJX's own physics NaN within a step, so the rollout's use of the
    # rule is checked with a bound every state passes (the quaternion's w is 1): all episodes -inf.
    monkeypatch.setattr(rollout, "BAD_STATE", 1e-3)
    eng = Engine(physics=PHYS, semantics=SEM, library=library, buckets=(2,), cache_dir=False)
    p = np.random.default_rng(4).normal(size=(2, cpg_network(golden).num_params))
    res = eng.evaluate([golden], [p], "rotation", duration=0.6)
    assert np.all(res.fitness[0] == -np.inf) and np.all(np.isfinite(res.samples[0]))
    assert eng.stats.nonfinite == 2


def test_cpg_keeps_float64_range_and_nan_targets_zero_the_controls(engine, golden):
    """SPEC §3.6: an RK4 map with |ω| > 14.1 rad/s grows every tick. The CPU runner's float64 state
    saturates the outputs where a float32 one overflows: at ω = 3e4, inf at the 3rd of a 1-s episode's
    4 control ticks and NaN targets at the 4th, which made the episode NaN. A NaN parameter makes NaN
    targets, and C MuJoCo then zeroes every control (mj_fwdActuation); so must the engine. Both
    episodes: finite, and the CPU runner's."""
    from mjxevo.brain.cpg import rk4_map, weight_matrix

    p = np.array([[3e4, -0.5, 2.0, 0.3], [np.nan, -0.5, 2.0, 0.3]])
    m32 = rk4_map(weight_matrix(cpg_network(golden), p[0])).astype(np.float32)
    s = np.full(6, np.pi / 4, np.float32)
    with np.errstate(all="ignore"):
        for _ in range(4):
            s = m32 @ s
    assert np.isnan(s[:3]).any()  # the plain float32 map this test guards against
    res = engine.evaluate([golden], [p], "rotation", duration=1.0)
    for j in range(2):
        ep = run_episode(golden, p[j], "rotation", SEM, engine.physics, duration=1.0)
        assert np.isfinite(ep.fitness) and np.isfinite(res.fitness[0][j]), j
        np.testing.assert_allclose(res.samples[0][j][:, :3], ep.positions, atol=5e-3)
        assert abs(res.fitness[0][j] - ep.fitness) < 0.02


def test_engine_rejects_bad_input(engine, golden):
    with pytest.raises(ValueError, match="parameters must have shape"):
        engine.evaluate([golden], [np.zeros((2, 3))], "rotation", duration=1.0)
    with pytest.raises(Exception, match="unknown task"):
        engine.evaluate([golden], [np.zeros((2, 4))], "swim", duration=1.0)
    n = cpg_network(golden).num_params
    with pytest.raises(ValueError, match="1 bodies but 2 templates"):
        engine.evaluate([golden], [np.zeros((1, n))], "rotation", duration=1.0, templates=[0, 1])
    small = next(i for i, t in enumerate(engine.library.templates) if t.num_hinges < golden.num_hinges)
    with pytest.raises(ValueError, match="does not hold this body"):
        engine.evaluate([golden], [np.zeros((1, n))], "rotation", duration=1.0, templates=[small])


def test_advance_steps_exactly_n_times_with_known_trip_counts():
    # The rollout's tick loop: lo fixed steps, then hi - lo masked ones (a traced bound would make a
    # host-synchronised while loop on GPUs). Counting steps shows each tick gets exactly its n.
    from mjxevo.sim.rollout import advance, segments
    from mjxevo.sim.timing import episode_schedule

    seg = segments(episode_schedule(30.0, 0.004))[:-1]
    lo, hi = int(seg.min()), int(seg.max())
    assert (lo, hi) == (49, 51)  # float64 time accumulation: 49-51 steps per 0.2 s tick
    step = lambda x: {"count": x["count"] + 1, "t": x["t"] + 0.004}  # noqa: E731
    def run(n):
        return advance(step, {"count": jnp.int32(0), "t": jnp.float32(0)}, n, lo, hi)

    for n in (49, 50, 51):
        out = jax.jit(run)(jnp.int32(n))
        assert int(out["count"]) == n
        np.testing.assert_allclose(float(out["t"]), 0.004 * n, rtol=1e-6)
    jaxpr = jax.make_jaxpr(run)(jnp.int32(50))
    prims = [e.primitive.name for e in jaxpr.jaxpr.eqns]
    assert prims.count("scan") == 2 and "while" not in prims  # fixed-length loops only, none bounded by n


@pytest.mark.parametrize("duration,dt", [(30.0, 0.004), (60.0, 0.001), (1.0, 0.03), (0.2, 0.004)])
def test_tick_runs_partition_the_ticks(duration, dt):
    # rollout.tick_runs: contiguous runs that cover every tick in order, each of one step count,
    # neighbours of different counts (so as few scans as the schedule allows).
    from mjxevo.sim.rollout import segments, tick_runs
    from mjxevo.sim.timing import episode_schedule

    seg = segments(episode_schedule(duration, dt))
    runs = tick_runs(seg)
    ticks = seg[:-1]
    assert all(b > a for a, b, _ in runs)
    assert [n for a, b, n in runs for _ in range(a, b)] == ticks.tolist()
    assert all(b1 == a2 and n1 != n2 for (_, b1, n1), (a2, _, n2) in zip(runs, runs[1:]))
    assert (runs[0][0] if runs else 0) == 0 and (runs[-1][1] if runs else 0) == len(ticks)


def test_scan_plan_uses_tick_runs_unless_there_are_too_many():
    from mjxevo.sim.rollout import MAX_TICK_RUNS, scan_plan, segments
    from mjxevo.sim.timing import episode_schedule

    seg = segments(episode_schedule(30.0, 0.004))
    assert scan_plan(seg, False) == [(0, 149, 49, 51)]
    assert scan_plan(seg, True) == [(0, 20, 50, 50), (20, 21, 51, 51), (21, 99, 50, 50), (99, 100, 49, 49), (100, 149, 50, 50)]
    ragged = segments(episode_schedule(60.0, 0.003))  # 66-67 steps a tick: runs of one or two ticks
    assert scan_plan(ragged, True) == scan_plan(ragged, False) == [(0, 299, 66, 67)]
    assert len(scan_plan(segments(episode_schedule(60.0, 0.001)), True)) == 11 <= MAX_TICK_RUNS
    assert scan_plan(segments(episode_schedule(0.2, 0.004)), True) == [(0, 0, 0, 0)]  # no tick inside the episode
    for runs in (MAX_TICK_RUNS, MAX_TICK_RUNS + 1):  # the limit itself: ticks alternating 5, 6, 5, ...
        seg = np.array([5 + i % 2 for i in range(runs)] + [5])
        assert len(scan_plan(seg, True)) == (runs if runs <= MAX_TICK_RUNS else 1)


def test_external_stream_stays_registered_until_its_last_wrapper_goes():
    # warp-lang 1.18: every wp.Stream(cuda_stream=h) registers h natively and its __del__ erases
    # it, so an old wrapper collected after a new one registered h broke graph capture on an H200
    # ("unknown stream"). A fake native table stands in for the CUDA runtime (no warp needed).
    from mjxevo.sim.engine import count_external_streams

    table: set[int] = set()  # a map keyed by handle: registering twice leaves one entry
    late: list = []  # a wrapper that the "GC" drops in the middle of the next register

    class Stream:  # the shape of warp._src.context.Stream
        def __init__(self, device=None, **kwargs):
            self.device, self.owner = device, "cuda_stream" not in kwargs
            self.cuda_stream = kwargs.get("cuda_stream", 99)
            table.add(self.cuda_stream)
            if late:
                late.clear()  # the old wrapper goes after the native register, before __init__ returns

        def __del__(self):
            table.discard(self.cuda_stream)

    count_external_streams(Stream)
    patched = Stream.__init__
    count_external_streams(Stream)  # idempotent: not wrapped twice
    assert Stream.__init__ is patched
    dev = object()
    a, b = Stream(dev, cuda_stream=7), Stream(dev, cuda_stream=7)
    owned = Stream(dev)
    del a
    assert 7 in table  # b still wraps it
    del b
    assert 7 not in table
    late.append(Stream(dev, cuda_stream=7))
    c = Stream(dev, cuda_stream=7)  # the old wrapper is collected during this register
    assert not late and 7 in table
    del c
    assert table == {99}
    del owned
    assert table == set()


def test_small_template_groups_run_on_c_mujoco_beside_the_programs(library, golden, tmp_path):
    """`cpu_below`: a template group of fewer bodies runs on C MuJoCo worker processes (exactly what
    CpuEngine computes for it), the other groups on the engine's programs (exactly as without it)."""
    from mjxevo.sim.cpu_engine import CpuEngine

    other = build_body([(T.CORE, -1, -1, 0), (T.HINGE, 0, 0, 0), (T.HINGE, 0, 2, 0), (T.HINGE, 0, 1, 1)])
    chain = _chain_body()
    hybrid = Engine(physics=ACCURATE, semantics=SEM, library=library, buckets=(8,), cache_dir=tmp_path, cpu_below=2, cpu_workers=2,
                    cpu_group_episodes=0)
    assert hybrid.placement(other).template == hybrid.placement(golden).template != hybrid.placement(chain).template
    rng = np.random.default_rng(3)
    bodies = [golden, chain, other]
    params = [rng.normal(size=(n, cpg_network(b).num_params)) for b, n in zip(bodies, (3, 3, 2))]
    with hybrid:
        res = hybrid.evaluate(bodies, params, "navigation", duration=1.0)
        assert hybrid.stats.cpu_episodes == 3 and hybrid.stats.episodes == 8 and res.on_cpu == (1,)
        assert 0 < hybrid.stats.cpu_s <= hybrid.stats.run_s  # the host's share finished within the call
        pinned = hybrid.evaluate([chain], [params[1]], "navigation", duration=1.0, templates=[hybrid.placement(chain).template])
        assert hybrid.stats.cpu_episodes == 3 and pinned.on_cpu == ()  # a pinned template keeps the body on the engine
    assert hybrid._cpu_pool is None
    # By episodes: the chain's group (3 episodes) is not the largest (5) and fits in 3.
    with Engine(physics=ACCURATE, semantics=SEM, library=library, buckets=(8,), cache_dir=tmp_path, cpu_below=0, cpu_workers=2,
                cpu_group_episodes=3) as by_episodes:
        again = by_episodes.evaluate(bodies, params, "navigation", duration=1.0)
        assert by_episodes.stats.cpu_episodes == 3 and again.on_cpu == (1,)
    for i in range(3):
        np.testing.assert_array_equal(again.fitness[i], res.fitness[i])
    gpu_only = Engine(physics=ACCURATE, semantics=SEM, library=library, buckets=(8,), cache_dir=tmp_path, cpu_below=0,
                      cpu_group_episodes=0)
    ref = gpu_only.evaluate(bodies, params, "navigation", duration=1.0)
    assert gpu_only.stats.cpu_episodes == 0 and gpu_only.stats.cpu_s == 0 and ref.on_cpu == ()
    for i in (0, 2):
        np.testing.assert_array_equal(res.fitness[i], ref.fitness[i])
        np.testing.assert_array_equal(res.samples[i], ref.samples[i])
    cpu = CpuEngine(ACCURATE, SEM, workers=1).evaluate([chain], [params[1]], "navigation", duration=1.0)
    np.testing.assert_array_equal(res.fitness[1], cpu.fitness[0])
    np.testing.assert_array_equal(res.samples[1], cpu.samples[0])
    assert res.samples[1].shape == ref.samples[1].shape and np.ptp(res.samples[1][:, :, 0]) > 1e-4
    assert not np.array_equal(pinned.samples[0], cpu.samples[0])  # the pinned call ran the engine's program


def test_offloaded_groups(library):
    """`Engine.offloaded`: groups of fewer than `cpu_below` bodies; then all but the group with the most
    episodes, smallest first, while all offloaded episodes (the small groups' too) total at most
    `cpu_group_episodes`, or `cpu_group_share` of the call's episodes where that is more."""
    def groups(*sizes):  # template -> (bodies, episodes each)
        return {ti: [(ti * 100 + i, j) for i in range(b) for j in range(e)] for ti, (b, e) in enumerate(sizes)}

    def off(gs, below, cap):
        return Engine(library=library, cache_dir=False, cpu_below=below, cpu_group_episodes=cap).offloaded(gs)

    g = groups((3, 10), (5, 10), (8, 10), (1, 10))  # 30, 50, 80 and 10 episodes
    assert off(g, 2, 0) == [3]
    assert off(g, 2, 39) == [3]  # the small group's 10 episodes count: 10 + 30 > 39
    assert off(g, 2, 40) == [3, 0]
    assert off(g, 2, 89) == [3, 0] and off(g, 2, 90) == [3, 0, 1]
    assert off(g, 2, 10**6) == [3, 0, 1]  # the largest group stays
    assert off(g, 0, 9) == [] and off(g, 0, 39) == [3] and off(g, 0, 40) == [3, 0]
    assert off(g, 9, 0) == [0, 1, 2, 3]  # every group small: all on C MuJoCo, as before
    assert off(groups((2, 10), (4, 5)), 0, 100) == [0]  # equal episodes: the higher template stays

    def off_share(gs, cap, share):
        return Engine(library=library, cache_dir=False, cpu_below=2, cpu_group_episodes=cap,
                      cpu_group_share=share).offloaded(gs)

    # 170 episodes: a share of 0.2 allows 34, 0.25 floor(42.5) = 42, 0.5 85; the larger budget counts
    assert off_share(g, 1, 0.2) == [3] and off_share(g, 1, 0.25) == [3, 0] and off_share(g, 1, 0.5) == [3, 0]
    assert off_share(g, 90, 0.25) == [3, 0, 1] and off_share(g, 1, 1.0) == [3, 0, 1]
    assert off_share(g, 0, 1.0) == [3]  # 0 episodes: the groups beside the largest stay, whatever the share
    assert Engine(library=library, cache_dir=False, cpu_group_episodes=7, cpu_group_share=0.1).offload_budget(100) == 10
    with pytest.raises(ValueError, match="cpu_group_episodes"):
        Engine(library=library, cache_dir=False, cpu_group_episodes=-1)
    with pytest.raises(ValueError, match="cpu_group_share"):
        Engine(library=library, cache_dir=False, cpu_group_share=1.5)


def test_merge_threshold_grows_with_the_call(library, monkeypatch):
    """`Engine.merge_threshold`: `merge_below`, or `merge_share` of the call's episodes where that is
    more; 0 `merge_below` keeps merging off whatever the share. `assign` merges at it, and lets fewer
    than `cpu_below` bodies (at least 1) of a group stay behind. CPU backends do not merge."""
    eng = Engine(library=library, cache_dir=False, merge_below=1024, merge_share=0.1)
    assert eng.merge_threshold(750) == 1024 and eng.merge_threshold(30_000) == 3000
    assert eng.merge_threshold(10_245) == 1024 and eng.merge_threshold(10_249) == 1024
    assert eng.merge_threshold(10_250) == 1025  # floor(0.1 x 10,250)
    assert Engine(library=library, cache_dir=False, merge_below=0, merge_share=0.5).merge_threshold(30_000) == 0
    assert Engine(library=library, cache_dir=False, merge_below=64, merge_share=0.0).merge_threshold(30_000) == 64
    if jax.default_backend() == "cpu":
        assert Engine(library=library, cache_dir=False).merge_threshold(30_000) == 0
        assert Engine(library=library, cache_dir=False, merge_below=1024).merge_share == 0.0
    seen = []

    def merge_groups(fits, eps, below, key, rest_below):
        seen.append((below, rest_below))
        return [f[0] for f in fits]

    monkeypatch.setattr(engine_module, "merge_groups", merge_groups)
    eng.assign([golden_body()] * 3, [10_000, 10_000, 12_000])
    Engine(library=library, cache_dir=False, merge_below=1024, cpu_below=4).assign([golden_body()], [30])
    assert seen == [(3200, 1), (1024, 4)]  # the bodies that stay of a group moved apart go to C MuJoCo
    for bad in ({"merge_below": -1}, {"merge_share": 1.5}, {"merge_share": -0.1}):
        with pytest.raises(ValueError, match="merge_"):
            Engine(library=library, cache_dir=False, **bad)


def test_c_mujoco_workers_do_not_import_jax():
    """The worker side (`cpu_pool`) loads MuJoCo only: a spawned worker must not bring JAX up."""
    import subprocess
    import sys

    code = "import sys, mjxevo.sim.cpu_pool; assert 'jax' not in sys.modules and 'warp' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_c_mujoco_jobs_cover_every_episode_once_in_small_jobs():
    """`cpu_pool.job_rows`: every row of every body exactly once, in order, in jobs of about
    total / (JOBS_PER_WORKER x workers) rows, none empty, none spanning two bodies."""
    from mjxevo.sim.cpu_pool import JOBS_PER_WORKER, job_rows

    for counts, workers in [((30,), 15), ((30, 30, 10), 15), ((30,) * 46, 15), ((7, 0, 3), 1), ((5,), 64)]:
        jobs = job_rows(counts, workers)
        per = max(1, -(-sum(counts) // (JOBS_PER_WORKER * workers)))
        seen = [(i, r) for i, rows in jobs for r in range(rows.start, rows.stop)]
        assert seen == [(i, r) for i, n in enumerate(counts) for r in range(n)]
        assert all(0 < rows.stop - rows.start <= per for _, rows in jobs)
    assert JOBS_PER_WORKER == 16  # the two counts below are worked out for it
    assert len(job_rows((30,) * 46, 15)) == 46 * 5  # 1,380 episodes: 6 a job, five a body, 230 jobs for 15 workers
    assert len(job_rows((30,), 15)) == 30  # one body's 30 episodes spread over every worker


def test_template_groups_hold_every_episode_once_in_body_order():
    groups = engine_module.template_groups([2, 0, 2, 1], [2, 1, 3, 0])
    assert groups == {2: [(0, 0), (0, 1), (2, 0), (2, 1), (2, 2)], 0: [(1, 0)], 1: []}
    assert sorted(p for eps in groups.values() for p in eps) == [(0, 0), (0, 1), (1, 0), (2, 0), (2, 1), (2, 2)]
