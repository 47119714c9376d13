"""Hinge trees: the tree of rigid bodies of a robot (SPEC §10) and a library of template trees.

Bricks are rigid, so a robot's kinematic tree is its *hinge tree*: the root (core) and one node per
hinge, each the child of its nearest hinge ancestor. MJX bakes the tree into the compiled program, so
robots are grouped into a few template trees that contain theirs.

A tree is canonical: a tuple of its children's canonical trees, sorted. `()` is a single node.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable

import numpy as np
from scipy.optimize import linear_sum_assignment

from mjxevo.body.modules import ModuleType
from mjxevo.body.tree import Body

Tree = tuple  # recursive: tuple[Tree, ...]

CORE_SLOTS = 4
HINGE_SLOTS = 1
MAX_NON_CORE_MODULES = 9


@functools.lru_cache(maxsize=None)
def size(t: Tree) -> int:
    """Number of nodes (hinges + 1)."""
    return 1 + sum(size(c) for c in t)


def num_hinges(t: Tree) -> int:
    return size(t) - 1


def min_bricks(t: Tree, root: bool = True) -> int:
    """Bricks a body needs to carry this hinge tree: a brick uses one slot and adds three."""
    base = CORE_SLOTS if root else HINGE_SLOTS
    return max(0, math.ceil((len(t) - base) / 2)) + sum(min_bricks(c, False) for c in t)


@functools.lru_cache(maxsize=None)
def _all_trees(n: int) -> tuple[Tree, ...]:
    if n == 1:
        return ((),)
    out: set[Tree] = set()

    def grow(remaining: int, bound: tuple[int, Tree] | None, acc: list[Tree]) -> None:
        if remaining == 0:
            out.add(tuple(sorted(acc)))
            return
        for k in range(1, remaining + 1):
            for t in _all_trees(k):
                if bound is None or (k, t) <= bound:  # non-increasing: each multiset once
                    grow(remaining - k, (k, t), acc + [t])

    grow(n - 1, None, [])
    return tuple(sorted(out))


def enumerate_hinge_trees(max_modules: int = MAX_NON_CORE_MODULES) -> list[Tree]:
    """All hinge trees of bodies with at most `max_modules` non-core modules (grid occupancy ignored)."""
    return [
        t
        for n in range(1, max_modules + 2)
        for t in _all_trees(n)
        if num_hinges(t) + min_bricks(t) <= max_modules
    ]


# --- merging and embedding ------------------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def supertree(a: Tree, b: Tree) -> Tree:
    """A smallest common supertree of two rooted trees (roots merged, children matched optimally)."""
    if not a:
        return b
    if not b:
        return a
    gain = np.array([[size(x) + size(y) - size(supertree(x, y)) for y in b] for x in a])
    rows, cols = linear_sum_assignment(-gain)
    matched_a, matched_b = set(rows.tolist()), set(cols.tolist())
    children = [supertree(a[i], b[j]) for i, j in zip(rows, cols)]
    children += [a[i] for i in range(len(a)) if i not in matched_a]
    children += [b[j] for j in range(len(b)) if j not in matched_b]
    return tuple(sorted(children))


def embeds(small: Tree, big: Tree) -> bool:
    """True iff `small` is a rooted subtree of `big` (parent-child preserved, root to root)."""
    return size(supertree(small, big)) == size(big)


def embedding(small: Tree, big: Tree) -> list[int]:
    """Map the pre-order nodes of `small` to pre-order nodes of `big` (raises if it does not embed)."""
    out: list[int] = []

    def match(s: Tree, b: Tree, b_index: int) -> None:
        out.append(b_index)
        if not s:
            return
        offsets = []
        k = b_index + 1
        for c in b:
            offsets.append(k)
            k += size(c)
        fits = np.array([[1.0 if embeds(x, y) else 0.0 for y in b] for x in s])
        rows, cols = linear_sum_assignment(-fits)
        if fits[rows, cols].sum() < len(s):
            raise ValueError("tree does not embed")
        by_row = dict(zip(rows.tolist(), cols.tolist()))
        for i, child in enumerate(s):
            match(child, b[by_row[i]], offsets[by_row[i]])

    match(small, big, 0)
    return out


def preorder_parents(t: Tree) -> list[int]:
    """Parent index of every node in pre-order (-1 for the root)."""
    parents: list[int] = []

    def visit(node: Tree, parent: int) -> None:
        me = len(parents)
        parents.append(parent)
        for c in node:
            visit(c, me)

    visit(t, -1)
    return parents


# --- a body's hinge tree ----------------------------------------------------------------------------
def rigid_body_parents(body: Body) -> list[int]:
    """For each hinge in DoF order, the DoF index of its nearest hinge ancestor, or -1 (the root)."""
    dof_of = {m: k for k, m in enumerate(body.dof_modules)}
    parents = []
    for m in body.dof_modules:
        p = body.modules[m].parent
        while p >= 0 and body.modules[p].type != ModuleType.HINGE:
            p = body.modules[p].parent
        parents.append(dof_of[p] if p >= 0 else -1)
    return parents


def hinge_tree(body: Body) -> tuple[Tree, list[int]]:
    """The canonical hinge tree and, for each node in its pre-order, the robot rigid body there
    (-1 = root, k = the servo body of DoF k)."""
    parents = rigid_body_parents(body)
    kids: dict[int, list[int]] = {}
    for k, p in enumerate(parents):
        kids.setdefault(p, []).append(k)

    def canon(node: int) -> Tree:
        return tuple(sorted(canon(c) for c in kids.get(node, [])))

    def order(node: int) -> list[int]:
        out = [node]
        for c in sorted(kids.get(node, []), key=canon):
            out += order(c)
        return out

    return canon(-1), order(-1)


# --- template library ----------------------------------------------------------------------------
def cover(trees: Iterable[Tree], max_hinges: int) -> list[Tree]:
    """Greedy cover: grow a template from the largest uncovered tree by the merge that adds fewest
    nodes (ties: the one covering most), until nothing fits under `max_hinges`. Deterministic."""
    uncovered = sorted(set(trees), key=lambda t: (-size(t), t))
    if any(num_hinges(t) > max_hinges for t in uncovered):
        raise ValueError(f"a tree has more than {max_hinges} hinges")
    templates: list[Tree] = []
    while uncovered:
        template = uncovered[0]
        while True:
            best = None
            for t in uncovered:
                if embeds(t, template):
                    continue
                merged = supertree(template, t)
                if num_hinges(merged) > max_hinges:
                    continue
                gained = sum(1 for u in uncovered if embeds(u, merged))
                key = (size(merged) - size(template), -gained, merged)
                if best is None or key < best[0]:
                    best = (key, merged)
            if best is None:
                break
            template = best[1]
        templates.append(template)
        uncovered = [u for u in uncovered if not embeds(u, template)]
    return sorted(templates, key=lambda t: (size(t), t))


def smallest_template(t: Tree, templates: list[Tree]) -> int:
    """Index of the smallest template containing `t` (templates sorted by size)."""
    for i, tpl in enumerate(templates):
        if embeds(t, tpl):
            return i
    raise ValueError(f"no template contains a hinge tree of {num_hinges(t)} hinges")
