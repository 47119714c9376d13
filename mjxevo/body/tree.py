"""The body tree: modules with parents, slots and rotations (SPEC §1.1-1.2, §3.2).

A `Body` is plain data. `modules` are in creation order (the decoder's breadth-first order), the core
first; every reference between modules (parent, children) is an index into `modules`. The "module id"
of the original (`Body.finalize`: depth-first pre-order in slot-index order) is kept as `Module.id`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from mjxevo.body.modules import (
    ACTOR_SLOT_ORDER,
    SLOT_NAMES,
    SLOT_QUARTER_TURNS,
    ModuleType,
)

IntVec3 = tuple[int, int, int]


@dataclasses.dataclass(frozen=True)
class Module:
    """One module of a body.

    Attributes:
      index: position in `Body.modules` (creation order).
      type: core, brick or hinge.
      parent: index of the parent module, -1 for the core.
      slot: slot index in the parent (see `modules.SLOT_NAMES`), -1 for the core.
      rotation: quarter turns of roll about the local attachment axis, 0 or 1.
      children: per slot of this module, the index of the child there or -1.
      decoder_position: integer cell in the decoder frame (CPPN inputs).
      chain_length: tree depth (core 0).
      id: the original's `Body.finalize` id.
    """

    index: int
    type: ModuleType
    parent: int
    slot: int
    rotation: int
    children: tuple[int, ...]
    decoder_position: IntVec3
    chain_length: int
    id: int


@dataclasses.dataclass(frozen=True)
class Body:
    """A robot body: modules in creation order, core first."""

    modules: tuple[Module, ...]

    def __post_init__(self) -> None:
        if not self.modules or self.modules[0].type != ModuleType.CORE:
            raise ValueError("a Body needs the core as its first module")

    # --- structure ------------------------------------------------------------------------------
    @property
    def num_modules(self) -> int:
        return len(self.modules)

    def count(self, kind: ModuleType) -> int:
        return sum(1 for m in self.modules if m.type == kind)

    @property
    def num_hinges(self) -> int:
        return self.count(ModuleType.HINGE)

    @property
    def num_bricks(self) -> int:
        return self.count(ModuleType.BRICK)

    def actor_order(self) -> list[int]:
        """Module indices in the actor traversal (SPEC §1.2): depth-first pre-order, core children
        front, back, left, right; brick children front, left, right."""
        order: list[int] = []

        def visit(i: int) -> None:
            order.append(i)
            m = self.modules[i]
            for slot in ACTOR_SLOT_ORDER[m.type]:
                c = m.children[slot]
                if c >= 0:
                    visit(c)

        visit(0)
        return order

    @property
    def dof_modules(self) -> list[int]:
        """Hinge module indices in DoF order (= joint order = CPG order)."""
        return [i for i in self.actor_order() if self.modules[i].type == ModuleType.HINGE]

    @property
    def dof_ids(self) -> list[int]:
        """The original's `dof_ids`: finalize ids of the hinges in DoF order."""
        return [self.modules[i].id for i in self.dof_modules]

    def path_to_core(self, i: int) -> list[int]:
        path = [i]
        while self.modules[path[-1]].parent >= 0:
            path.append(self.modules[path[-1]].parent)
        return path

    def tree_distance(self, a: int, b: int) -> int:
        """Number of tree edges between modules a and b."""
        pa, pb = self.path_to_core(a), self.path_to_core(b)
        depth_b = {m: k for k, m in enumerate(pb)}
        for k, m in enumerate(pa):
            if m in depth_b:
                return k + depth_b[m]
        raise AssertionError("modules of one body share the core")

    # --- grid frame (SPEC §3.2) ------------------------------------------------------------------
    def grid_position(self, i: int) -> IntVec3:
        """Integer position in the grid frame (front +x, left +y, up +z), as `Body.grid_position`."""
        pos = np.zeros(3)
        m = self.modules[i]
        while m.parent >= 0:
            parent = self.modules[m.parent]
            pos = rot_x(m.rotation) @ pos
            pos = pos + np.array([1.0, 0.0, 0.0])
            pos = rot_z(SLOT_QUARTER_TURNS[parent.type][m.slot]) @ pos
            pos = np.round(pos)
            m = parent
        return (int(pos[0]), int(pos[1]), int(pos[2]))

    def grid_positions(self) -> list[IntVec3]:
        return [self.grid_position(i) for i in range(self.num_modules)]

    def slot_name(self, i: int) -> str | None:
        m = self.modules[i]
        if m.parent < 0:
            return None
        return SLOT_NAMES[self.modules[m.parent].type][m.slot]


# Exact (cos, sin) of quarter turns: module orientations are signed permutation matrices, so we
# never let cos(pi/2) = 6e-17 leak into positions, quaternions or inertias.
_COS_SIN = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))


def rot_z(quarter_turns: int) -> np.ndarray:
    """Yaw by k quarter turns about the local z axis, exactly."""
    c, s = _COS_SIN[quarter_turns % 4]
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_x(quarter_turns: int) -> np.ndarray:
    """Roll by k quarter turns about the local x axis (the attachment axis), exactly."""
    c, s = _COS_SIN[quarter_turns % 4]
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def finalize_ids(types: Sequence[ModuleType], children: Sequence[Sequence[int]]) -> list[int]:
    """`Body.finalize` ids: depth-first pre-order over children in slot-index order."""
    ids = [-1] * len(types)
    counter = 0

    def visit(i: int) -> None:
        nonlocal counter
        ids[i] = counter
        counter += 1
        for c in children[i]:
            if c >= 0:
                visit(c)

    visit(0)
    return ids


def build_body(
    parts: Sequence[tuple[ModuleType, int, int, int]],
    decoder_positions: Sequence[IntVec3] | None = None,
    chain_lengths: Sequence[int] | None = None,
) -> Body:
    """Build a Body from (type, parent index, slot, rotation) tuples in creation order.

    The first part must be (CORE, -1, -1, 0). Decoder positions and chain lengths, when not given,
    are derived from the tree (decoder = (grid_y, -grid_x, grid_z), SPEC §2.6).
    """
    n = len(parts)
    if n == 0 or parts[0][0] != ModuleType.CORE or parts[0][1] != -1:
        raise ValueError("the first part must be the core with parent -1")
    children: list[list[int]] = [[-1] * len(SLOT_NAMES[ModuleType(p[0])]) for p in parts]
    depth = [0] * n
    for i, (kind, parent, slot, rotation) in enumerate(parts[1:], start=1):
        if kind == ModuleType.CORE:
            raise ValueError(f"part {i}: only one core is allowed")
        if not 0 <= parent < i:
            raise ValueError(f"part {i}: parent {parent} must be an earlier part")
        if not 0 <= slot < len(children[parent]):
            raise ValueError(f"part {i}: slot {slot} does not exist on a {ModuleType(parts[parent][0]).name}")
        if children[parent][slot] >= 0:
            raise ValueError(f"part {i}: slot {slot} of part {parent} is already taken")
        if rotation not in (0, 1):
            raise ValueError(f"part {i}: rotation must be 0 or 1 quarter turns, got {rotation}")
        children[parent][slot] = i
        depth[i] = depth[parent] + 1
    types = [ModuleType(p[0]) for p in parts]
    ids = finalize_ids(types, children)
    placeholder = Body(
        tuple(
            Module(i, types[i], p[1], p[2], p[3], tuple(children[i]), (0, 0, 0), depth[i], ids[i])
            for i, p in enumerate(parts)
        )
    )
    if decoder_positions is None:
        decoder_positions = [(gy, -gx, gz) for gx, gy, gz in placeholder.grid_positions()]
    if chain_lengths is None:
        chain_lengths = depth
    return Body(
        tuple(
            dataclasses.replace(m, decoder_position=tuple(decoder_positions[i]), chain_length=chain_lengths[i])
            for i, m in enumerate(placeholder.modules)
        )
    )
