"""Hinge trees and the template library (issue 3, item 1)."""

import numpy as np
import pytest

from mjxevo.body import develop
from mjxevo.body import genotype as G
from mjxevo.sim import hinge_trees as ht
from mjxevo.sim.templates import TemplateLibrary, max_boxes, merge_groups


@pytest.fixture(scope="module")
def library():
    return TemplateLibrary.build()


def test_enumeration_counts():
    trees = ht.enumerate_hinge_trees()
    assert len(trees) == 327  # SPEC §10 (grid occupancy ignored), 0-hinge body included
    assert max(ht.num_hinges(t) for t in trees) == 9
    # rooted unordered trees with n nodes: 1, 1, 2, 4, 9, 20, 48, 115, 286, 719 (OEIS A000081)
    assert [len(ht._all_trees(n)) for n in range(1, 11)] == [1, 1, 2, 4, 9, 20, 48, 115, 286, 719]


def test_supertree_and_embedding():
    a = ((), ((),))  # root with a leaf and a chain of 2
    b = (((), ()),)  # root with one child that has two leaves
    s = ht.supertree(a, b)
    assert ht.embeds(a, s) and ht.embeds(b, s)
    assert ht.size(s) == 5  # chain child merged with the branching child
    assert not ht.embeds(b, a)
    emb = ht.embedding(a, s)
    parents_a, parents_s = ht.preorder_parents(a), ht.preorder_parents(s)
    assert emb[0] == 0 and len(set(emb)) == len(emb)
    for u, p in enumerate(parents_a):
        if p >= 0:
            assert parents_s[emb[u]] == emb[p]


def test_every_hinge_tree_fits_a_template(library):
    trees = ht.enumerate_hinge_trees()
    for t in trees:
        # even the most boxes any robot with this hinge tree can put on each body fit some template
        worst = max_boxes(t)
        i = library.index(t, worst)
        tpl = library.templates[i]
        assert ht.embeds(t, tpl.tree)
        assert tpl.num_hinges <= library.max_hinges
        for u, v in enumerate(ht.embedding(t, tpl.tree)):
            assert tpl.geom_slots[v] >= worst[u]
        # padding bound of the tiered cover: h hinges sit in a template of at most h + max(1, ceil(slack h))
        h = ht.num_hinges(t)
        assert tpl.num_hinges <= max(h, min(library.max_hinges, h + max(1, int(np.ceil(library.slack * h)))))


def test_tight_templates_hold_typical_bodies(library):
    """Geom slots of the tight templates come from a fixed sample; on an independent sample every body
    fits and the geom padding stays far below the wide (worst-case) slots' 2.4x."""
    from mjxevo.sim.templates import node_boxes

    rng = np.random.default_rng(99)
    db = G.innovation_database()
    slots = boxes_total = 0
    for _ in range(300):
        body = develop(G.random_drifted_genome(rng, db, 30))
        if not body.num_hinges:
            continue
        tree, _, boxes = node_boxes(body)
        i = library.index(tree, boxes)
        tpl = library.templates[i]
        assert all(boxes[u] <= tpl.geom_slots[v] for u, v in enumerate(ht.embedding(tree, tpl.tree)))
        slots += tpl.num_geoms
        boxes_total += sum(boxes)
    assert slots / boxes_total < 1.8


def test_library_is_deterministic_and_bounded(library):
    again = TemplateLibrary.build.__wrapped__()  # a fresh build, bypassing the lru_cache
    assert again is not library and again == library
    # Programs a run can need: one per (template, bucket, task, duration); both bounded here.
    assert len(library.templates) <= 128
    assert 0 < library.num_tight < len(library.templates)


def test_hinge_tree_of_bodies_matches_rigid_bodies():
    from mjxevo.model import rigid_bodies

    rng = np.random.default_rng(4)
    db = G.innovation_database()
    for _ in range(60):
        g = G.random_initial_genome(rng, db)
        for _ in range(int(rng.integers(0, 10))):
            g = G.mutate(g, db, G.draw_multineat_seed(rng))
        body = develop(g)
        tree, order = ht.hinge_tree(body)
        rbs = rigid_bodies(body)
        assert ht.num_hinges(tree) == body.num_hinges == len(rbs) - 1
        parents = ht.preorder_parents(tree)
        for u, p in enumerate(parents):
            if p >= 0:  # the rigid body at node u hangs from the one at node p
                assert rbs[order[u] + 1].parent == (0 if order[p] == -1 else order[p] + 1)


def test_golden_body_tree(golden):
    tree, order = ht.hinge_tree(golden)
    assert tree == ((), (), ())  # three hinges, all on the root body (one via the back brick)
    assert order[0] == -1 and sorted(order[1:]) == [0, 1, 2]


def test_merge_groups_moves_small_groups_into_shared_templates():
    key = lambda t: (t, 0, t)  # template t is larger than t - 1
    # bodies 0, 1 fit template 0 or 5; body 2 fits 1 or 5; body 3 fits only 2; body 4 fits 3 or 4
    fits = [[0, 5], [0, 5], [1, 5], [2], [3, 4]]
    eps = [30, 30, 30, 30, 30]
    assert merge_groups(fits, eps, 0, key) == [0, 0, 1, 2, 3]  # off: smallest templates
    merged = merge_groups(fits, eps, 100, key)
    assert merged[:3] == [5, 5, 5]  # the groups of 0 and 1 share the unused template 5
    assert merged[3] == 2 and merged[4] in (3, 4)  # nothing else holds them: left alone
    # a group at or above the threshold stays; the small one joins it when it can
    assert merge_groups([[0, 1], [1]], [30, 200], 100, key) == [1, 1]
    assert merge_groups([[0, 1], [1]], [200, 200], 100, key) == [0, 1]
    # every body stays in a template that holds it
    for choice, f in zip(merged, fits):
        assert choice in f


def test_merge_groups_moves_the_bodies_a_large_group_holds():
    """A small group that cannot move whole sends the bodies that a group at or above the threshold
    holds into it (the smallest such template for each), if fewer than `rest_below` of its bodies
    stay (a study round: 86 of 87 move, 1 stays)."""
    key = lambda t: (t, 0, t)
    # template 0: bodies 0-2, which 1 and 3 also hold, and body 3, which only 2 also holds (80 episodes);
    # template 1: bodies 4-9 (200); template 3: body 10 (150)
    fits = [[0, 1, 3]] * 3 + [[0, 2]] + [[1]] * 6 + [[3]]
    eps = [20] * 4 + [40, 40, 30, 30, 30, 30] + [150]
    smallest = [f[0] for f in fits]
    assert merge_groups(fits, eps, 100, key, rest_below=2) == [1, 1, 1, 0] + [1] * 6 + [3]
    # one body would stay: not fewer than 1 (the default), so the group stays whole
    assert merge_groups(fits, eps, 100, key) == smallest
    # at 151 only template 1 is large; at 201 none is, and no small group can move whole: all stay
    assert merge_groups(fits, eps, 151, key, rest_below=2) == [1, 1, 1, 0] + [1] * 6 + [3]
    assert merge_groups(fits, eps, 201, key, rest_below=2) == smallest
    # two bodies that no large group holds: they stay, and so do the others, unless 3 may stay
    two = fits[:2] + [[0, 2]] * 2 + fits[4:]
    assert merge_groups(two, eps, 100, key, rest_below=2) == smallest
    assert merge_groups(two, eps, 100, key, rest_below=3) == [1, 1, 0, 0] + [1] * 6 + [3]
    # body 3 fitting template 1 too: the group moves whole, as before
    whole = [[0, 1, 3]] * 4 + fits[4:]
    assert merge_groups(whole, eps, 100, key) == [1] * 10 + [3]


def test_gpu_library_holds_every_tree_in_few_templates():
    from mjxevo.sim.engine import GPU_LIBRARY
    from mjxevo.sim.templates import node_boxes

    lib = TemplateLibrary.build(*GPU_LIBRARY)
    assert len(lib.templates) <= 16  # every program a GPU run can need, per bucket, task and duration
    for t in ht.enumerate_hinge_trees():
        worst = max_boxes(t)
        tpl = lib.templates[lib.index(t, worst)]
        assert all(tpl.geom_slots[v] >= worst[u] for u, v in enumerate(ht.embedding(t, tpl.tree)))
    # one generation of drifted bodies, merged as the GPU engine does, shares very few programs
    rng = np.random.default_rng(7)
    db = G.innovation_database()
    fits = []
    while len(fits) < 25:
        body = develop(G.random_drifted_genome(rng, db, 20))
        if body.num_hinges:
            fits.append(lib.fitting(*node_boxes(body)[::2]))
    assert len(set(merge_groups(fits, [30] * 25, 1024, lib.size_key))) <= 3
