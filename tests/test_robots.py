"""Random robots end to end on CPU MuJoCo: genome -> body -> MJCF -> 1 s episode (issue 2, item 8)."""

import mujoco
import numpy as np

from mjxevo.body import develop
from mjxevo.body import genotype as G
from mjxevo.brain import genotype as B
from mjxevo.brain import brain_layout, extract_params
from mjxevo.config import REFERENCE_PHYSICS, semantics
from mjxevo.model import mjcf, spawn_height
from mjxevo.sim.cpu import run_episode


def _bodies(n, seed):
    rng = np.random.default_rng(seed)
    db = G.innovation_database()
    out = []
    while len(out) < n:
        g = G.random_drifted_genome(rng, db, 19)
        out.append((develop(g, "argmin" if len(out) % 2 == 0 else "argmax"), rng))
    return out


def test_200_random_bodies_compile_and_simulate_one_second():
    hinge_counts = []
    for k, (body, rng) in enumerate(_bodies(200, seed=2024)):
        sem = semantics("reference" if k % 2 == 0 else "clean")
        xml = mjcf(body, sem, REFERENCE_PHYSICS)
        model = mujoco.MjModel.from_xml_string(xml)
        assert model.nu == 2 * body.num_hinges and model.njnt == 1 + body.num_hinges
        assert model.ngeom == 1 + 1 + body.num_bricks + 3 * body.num_hinges  # floor, core, boxes
        params = extract_params(brain_layout(body), B.random_genotype(rng))
        ep = run_episode(body, params, "rotation" if k % 4 < 2 else "navigation", sem, REFERENCE_PHYSICS, duration=1.0, model_xml=xml)
        assert not ep.diverged, f"body {k} diverged"
        assert np.all(np.isfinite(ep.positions)) and np.all(np.isfinite(ep.quaternions))
        assert np.isfinite(ep.fitness)
        assert ep.positions.shape == (6, 3)
        np.testing.assert_allclose(ep.positions[0], [0, 0, spawn_height(body)])
        assert np.all(np.abs(ep.positions[:, :2]) < 1.0)  # 1 s cannot carry a robot a metre
        hinge_counts.append(body.num_hinges)
    assert max(hinge_counts) >= 7 and min(hinge_counts) == 0
