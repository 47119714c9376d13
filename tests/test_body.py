"""Body genotype, decoder and descriptors against SPEC §1.2, §2 and §8.2."""

import collections
import random

import multineat
import numpy as np
import pytest

from mjxevo.body import ModuleType as T
from mjxevo.body import build_body, descriptors, develop
from mjxevo.body import genotype as G
from mjxevo.body.descriptors import to_grid_cells
from mjxevo.brain.genotype import NUM_ROWS, brain_layout, row_index
from mjxevo.config import semantics


def test_golden_structure(golden):
    assert golden.dof_modules == [1, 5, 2]  # front, back->front, left
    assert [golden.grid_position(i) for i in golden.dof_modules] == [(1, 0, 0), (-2, 0, 0), (0, 1, 0)]
    assert [row_index(golden.grid_position(i)) for i in golden.dof_modules] == [243, 240, 264]
    # finalize ids: DFS pre-order in slot order: core 0, front hinge 1, its brick 2, back brick 3,
    # its hinge 4, left hinge 5.
    assert [m.id for m in golden.modules] == [0, 1, 5, 3, 2, 4]
    assert golden.dof_ids == [1, 4, 5]


def test_seed_42_initial_population_matches_original():
    """SPEC §2.3: with Random(42) (multineat seed, then brain seed, per robot) 46 of 50 bodies have
    10 modules and 4 are core-only."""
    rng = random.Random(42)
    db = G.innovation_database()
    sizes = []
    for _ in range(50):
        genome = G.initial_genome(db, rng.randint(0, 2**31))
        rng.randint(0, 2**63)  # the brain's seed comes next in the original's stream
        sizes.append(develop(genome).num_modules)
    assert collections.Counter(sizes) == {10: 46, 1: 4}


def test_multineat_parameters_are_specs():
    """SPEC §2.2: the original's settings and the MultiNEAT defaults that matter, pinned whatever the
    installed multineat's defaults are. LinkTries and SplitRecurrent as the original ran them, from
    multineat 0.12's constructor; SPEC lists the values of Parameters.Reset(), which it does not call."""
    p = G.PARAMS
    spec = {"MutateAddNeuronProb": 0.01, "MutateAddLinkProb": 0.08, "MutateRemLinkProb": 0.02,
            "MutateWeightsProb": 0.90, "MutateNeuronActivationTypeProb": 0.03, "MaxWeight": 8.0,
            "WeightMutationMaxPower": 0.2, "WeightReplacementMaxPower": 1.0, "RecurrentProb": 0.0,
            "MutateWeightsSevereProb": 0.25, "WeightMutationRate": 1.0, "WeightReplacementRate": 0.2,
            "MutateRemSimpleNeuronProb": 0.0, "MutateAddLinkFromBiasProb": 0.0, "LinkTries": 32}
    for name, value in spec.items():
        assert getattr(p, name) == pytest.approx(value), name
    assert (p.AllowLoops, p.DontUseBiasNeuron, p.MutateOutputActivationFunction) == (False,) * 3
    assert p.SplitRecurrent  # with LinkTries 32: multineat 0.12's constructor, which the original used, not SPEC's Reset() values
    fresh = multineat.Parameters()
    assert (fresh.LinkTries, fresh.SplitRecurrent) == (32, True)  # the original's multineat.Parameters()


def test_initial_genome_starts_from_zero_weight_perceptron():
    g = G.initial_genome(G.innovation_database(), seed=1)
    assert g.NumInputs() == 5 and g.NumOutputs() == 5
    outs = [n for n in g.NeuronGenes if n.Type == G.multineat.NeuronType.OUTPUT]
    assert all(abs(n.A - 3.025) < 1e-12 for n in outs)
    assert all(n.ActFunction == G.multineat.ActivationFunction.TANH for n in outs)
    assert all(abs(link.Weight) <= 8.0 for link in g.LinkGenes)


def _random_genomes(n, seed, mutations=0):
    rng = np.random.default_rng(seed)
    db = G.innovation_database()
    genomes = []
    for _ in range(n):
        g = G.random_initial_genome(rng, db)
        for _ in range(mutations):
            g = G.mutate(g, db, G.draw_multineat_seed(rng))
        genomes.append(g)
    return genomes


@pytest.mark.parametrize("rule", ["argmin", "argmax"])
def test_decoder_invariants_on_random_and_mutated_genomes(rule):
    genomes = _random_genomes(150, seed=7) + _random_genomes(100, seed=8, mutations=15)
    sizes = collections.Counter()
    for g in genomes:
        body = develop(g, rule)
        sizes[body.num_modules] += 1
        assert 1 <= body.num_modules <= 10
        grid = body.grid_positions()
        assert len(set(grid)) == len(grid), "two modules in one grid cell"
        decoder = [m.decoder_position for m in body.modules]
        assert len(set(decoder)) == len(decoder)
        for m, (gx, gy, gz) in zip(body.modules, grid):
            assert m.decoder_position == (gy, -gx, gz)  # SPEC §2.6 frame relation
            assert m.chain_length == (0 if m.parent < 0 else body.modules[m.parent].chain_length + 1)
            assert m.rotation in (0, 1)
        layout = brain_layout(body)  # raises if a connection maps to no gene
        assert all(0 <= r < NUM_ROWS for r in layout.rows)
        assert all(35 <= r <= 449 for r in layout.rows)
        assert len(layout.gene_indices) == body.num_hinges + len(layout.network.connections)
        assert sorted(body.actor_order()) == list(range(body.num_modules))
    assert len(sizes) > 2  # the sample is not degenerate


def test_decision_rule_changes_bodies():
    genomes = _random_genomes(30, seed=3)
    differ = sum(
        [m.type for m in develop(g, "argmin").modules] != [m.type for m in develop(g, "argmax").modules] for g in genomes
    )
    assert differ > 10
    with pytest.raises(ValueError, match="decision rule"):
        develop(genomes[0], "median")


def test_first_core_slot_is_front_in_decoder_frame():
    for g in _random_genomes(40, seed=11):
        body = develop(g)
        for m in body.modules[1:]:
            if m.parent == 0:
                expected = {0: (0, -1, 0), 3: (1, 0, 0), 2: (0, 1, 0), 1: (-1, 0, 0)}[m.slot]
                assert m.decoder_position == expected


def test_serialization_round_trip(tmp_path):
    for g in _random_genomes(10, seed=5, mutations=3):
        text = G.serialize(g)
        back = G.deserialize(text)
        assert G.serialize(back) == text
        assert [(m.type, m.parent, m.slot, m.rotation) for m in develop(back).modules] == [
            (m.type, m.parent, m.slot, m.rotation) for m in develop(g).modules
        ]
    path = tmp_path / "g.json"
    G.write_genome(g, path)
    assert G.serialize(G.read_genome(path)) == G.serialize(g)


@pytest.mark.parametrize(
    "text, message",
    [("", "not a serialized"), ("hello", "not a serialized"), ('{"value0": 1}', "malformed")],
)
def test_malformed_genome_text_is_rejected(tmp_path, text, message):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(G.GenomeFormatError, match=message) as info:
        G.read_genome(path)
    assert str(path) in str(info.value)


def test_missing_genome_file(tmp_path):
    with pytest.raises(G.GenomeFormatError, match="cannot read"):
        G.read_genome(tmp_path / "nope.json")
    binary = tmp_path / "genome.bin"
    binary.write_bytes(b"\x89PNG\r\n")
    with pytest.raises(G.GenomeFormatError, match=f"{binary}: not a serialized MultiNEAT genome \\(not UTF-8 text: byte 0"):
        G.read_genome(binary)


def test_mutation_is_one_step_and_leaves_parent_alone():
    db = G.innovation_database()
    parent = G.initial_genome(db, 3)
    before = G.serialize(parent)
    changed = 0
    for seed in range(20):
        child = G.mutate(parent, db, seed)
        assert G.serialize(parent) == before
        changed += G.serialize(child) != before
        assert not child.FailsConstraints(G.PARAMS)
    assert changed >= 15  # weight mutation (p 0.9 of the roulette) almost always changes something


def test_reference_crossover_is_copy_of_parent1_and_clean_mixes():
    db = G.innovation_database()
    p1, p2 = G.initial_genome(db, 1), G.initial_genome(db, 2)
    assert G.serialize(p1) != G.serialize(p2)
    for seed in range(20):  # SPEC §2.5: 20 of 20 equal parent 1 when the ids are equal
        assert G.serialize(G.crossover(p1, p2, seed)) == G.serialize(p1)
    q1, q2 = G.with_id(p1, 1), G.with_id(p2, 2)
    weights1 = sorted(link.Weight for link in q1.LinkGenes)
    mixed = sum(sorted(link.Weight for link in G.crossover(q1, q2, s).LinkGenes) != weights1 for s in range(20))
    assert mixed > 0


def test_clean_crossover_takes_structure_from_the_fitter_parent():
    """NEAT: the disjoint and excess genes come from the fitter parent only. So a child has every link
    innovation of the fitter parent that the other lacks, and none of the other's own ones. Without
    the fitness, MultiNEAT would pick the donor by link count or parent order."""
    rng = np.random.default_rng(3)
    db = G.innovation_database()
    innovations = lambda g: {link.InnovationID for link in g.LinkGenes}  # noqa: E731
    a, b = G.random_initial_genome(rng, db), G.random_initial_genome(rng, db)
    while not (innovations(a) - innovations(b) and innovations(b) - innovations(a)):  # each has its own links
        a, b = G.mutate(a, db, G.draw_multineat_seed(rng)), G.mutate(b, db, G.draw_multineat_seed(rng))
    a, b = G.with_id(a, 1), G.with_id(b, 2)
    only_a, only_b = innovations(a) - innovations(b), innovations(b) - innovations(a)
    for seed in range(5):
        for fa, fb, fitter in [(1.0, 0.0, "a"), (0.0, 1.0, "b"), (-np.inf, 0.3, "b")]:
            child = innovations(G.crossover(a, b, seed, fa, fb))
            own, other = (only_a, only_b) if fitter == "a" else (only_b, only_a)
            assert own <= child and not child & other, (seed, fa, fb)
    assert a.GetFitness() == 0.0 and b.GetFitness() == 0.0  # the parents are not modified


def _chain(parts):
    return build_body([(T.CORE, -1, -1, 0), *parts])


def test_descriptors_golden(golden):
    d = descriptors(golden)
    assert d.absolute_size == 6 and d.num_bricks == 2 and d.num_hinges == 3
    assert d.proportion == pytest.approx(1 / 5)  # grid 5 x 2 x 1
    assert d.rel_num_limbs == pytest.approx(1 / 2)  # 1 leaf brick / (2 - max(0, 0))
    assert d.branching == 0.0  # den = min(max(0, (6-2)//3), 1 + 2) = 1, no full brick or core
    assert d.symmetry == 0.0
    assert d.coverage == pytest.approx(6 / 10)


def test_descriptors_symmetric_cross():
    # Core with a brick on each of the 4 sides: full core, mirror-symmetric in x and y.
    body = _chain([(T.BRICK, 0, 0, 0), (T.BRICK, 0, 1, 0), (T.BRICK, 0, 2, 0), (T.BRICK, 0, 3, 0)])
    d = descriptors(body)
    assert d.proportion == pytest.approx(1 / 3)
    assert d.num_bricks == 4
    assert d.rel_num_limbs == pytest.approx(4 / 4)  # 4 leaf bricks / (4 - max(0, 0))
    assert d.branching == pytest.approx(1 / 1)  # core full; den = min(max(0, (5-2)//3), 5) = 1
    # yz plane (mirror x): 3 on the plane, front/back bricks match: 2 / (5 - 3) = 1
    assert d.symmetry == pytest.approx(1.0)


def test_descriptors_hinge_only_and_core_only():
    core = _chain([])
    d = descriptors(core)
    assert (d.absolute_size, d.proportion, d.rel_num_limbs, d.branching, d.symmetry) == (1, 1.0, 0.0, 0.0, 0.0)
    hinges = _chain([(T.HINGE, 0, 0, 0), (T.HINGE, 1, 0, 0)])
    d = descriptors(hinges)
    assert d.rel_num_limbs == 0.0 and d.num_bricks == 0
    assert d.symmetry == 0.0  # all on the xy plane (z), one-sided in x, on-axis in y
    front_back = _chain([(T.BRICK, 0, 0, 0), (T.BRICK, 0, 2, 0)])
    assert descriptors(front_back).symmetry == pytest.approx(1.0)  # mirror in x: 2 / (3 - 1)


def test_rotated_brick_makes_a_3d_body():
    # A front brick rolled by pi/2: its LEFT child points up, to grid (1, 0, 1) (SPEC §3.2 walk).
    body = _chain([(T.BRICK, 0, 0, 1), (T.BRICK, 1, 2, 0)])
    assert body.grid_position(2) == (1, 0, 1)
    assert body.modules[2].decoder_position == (0, -1, 1)
    d = descriptors(body)
    assert d.proportion == pytest.approx(1 / 2)  # grid 2 x 1 x 2
    assert d.symmetry == 0.0


def test_descriptor_grid_of_a_turned_hinge_child():
    """The original's `Body.to_grid` puts a hinge's child one cell along world +x from the hinge,
    whatever the hinge's orientation (revolve2 0.3 `_GridMaker`); the true cell is `grid_position`."""
    body = _chain([(T.HINGE, 0, 3, 0), (T.BRICK, 1, 0, 0)])  # core, left hinge, brick on it
    assert body.grid_position(2) == (0, 2, 0)
    assert to_grid_cells(body) == [(0, (0, 0, 0)), (1, (0, 1, 0)), (2, (1, 1, 0))]
    ref, clean = descriptors(body, "to_grid"), descriptors(body, "grid_position")
    assert (ref.proportion, ref.coverage) == (1 / 2, 3 / 4)  # grid 2 x 2 x 1
    assert (clean.proportion, clean.coverage) == (1 / 3, 1.0)  # grid 1 x 3 x 1
    assert descriptors(body) == ref  # reference is the default
    assert semantics("reference").descriptor_grid == "to_grid"
    assert semantics("clean").descriptor_grid == "grid_position"
    with pytest.raises(ValueError, match="descriptor grid"):
        descriptors(body, "voxels")


def test_descriptor_grid_cells_can_overlap_as_in_the_original():
    # Core, front brick with a hinge on its left (true cell (1, 1, 0)); core, left hinge with a brick
    # (true cell (0, 2, 0), to_grid (1, 1, 0)): the brick, visited later, takes the hinge's cell.
    body = _chain([(T.BRICK, 0, 0, 0), (T.HINGE, 1, 2, 0), (T.HINGE, 0, 3, 0), (T.BRICK, 3, 0, 0)])
    assert [body.grid_position(i) for i in range(5)] == [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 2, 0)]
    assert to_grid_cells(body) == [(0, (0, 0, 0)), (1, (1, 0, 0)), (2, (1, 1, 0)), (3, (0, 1, 0)), (4, (1, 1, 0))]
    ref, clean = descriptors(body, "to_grid"), descriptors(body, "grid_position")
    assert (ref.proportion, ref.coverage) == (1 / 2, 5 / 4)  # 5 modules in 4 cells, as the original reports
    assert (clean.proportion, clean.coverage) == (1 / 3, 5 / 6)
    assert ref.symmetry == clean.symmetry == 0.0  # flat, and the core sits at the edge in x and y


def test_build_body_rejects_bad_trees():
    with pytest.raises(ValueError, match="core"):
        build_body([(T.BRICK, -1, -1, 0)])
    with pytest.raises(ValueError, match="already taken"):
        _chain([(T.BRICK, 0, 0, 0), (T.HINGE, 0, 0, 0)])
    with pytest.raises(ValueError, match="slot"):
        _chain([(T.HINGE, 0, 0, 0), (T.BRICK, 1, 1, 0)])
