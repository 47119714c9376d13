"""Morphological descriptors stored per individual (SPEC §8.2), on the 3D grid frame.

Proportion, symmetry and coverage are read off a grid of the body. The original built it with
revolve2's `Body.to_grid` (`_GridMaker`), which places a hinge's child one cell along the world +x
from the hinge and with the child's own roll only, dropping the hinge's orientation; below a turned
hinge, modules then land elsewhere than `Body.grid_position` puts them, and can share a cell (the
later one in its visiting order stays). `grid="to_grid"` (the `reference` profile) replicates that;
`grid="grid_position"` (`clean`) uses the modules' true cells.
"""

from __future__ import annotations

import dataclasses
from typing import Literal, get_args

import numpy as np

from mjxevo.body.modules import ACTOR_SLOT_ORDER, SLOT_QUARTER_TURNS, ModuleType
from mjxevo.body.tree import Body, IntVec3, rot_x, rot_z

Grid = Literal["to_grid", "grid_position"]
GRIDS: tuple[str, ...] = get_args(Grid)


@dataclasses.dataclass(frozen=True)
class Descriptors:
    absolute_size: int
    proportion: float
    num_bricks: int
    rel_num_limbs: float
    symmetry: float
    branching: float
    num_hinges: int
    coverage: float


def to_grid_cells(body: Body) -> list[tuple[int, IntVec3]]:
    """(module index, cell) as revolve2's `_GridMaker` visits and places them: depth-first from the
    core, core children front, back, left, right, brick children front, left, right."""
    cells: list[tuple[int, IntVec3]] = []
    x = np.array([1.0, 0.0, 0.0])

    def visit(i: int, position: np.ndarray, orientation: np.ndarray) -> None:
        cells.append((i, (int(round(position[0])), int(round(position[1])), int(round(position[2])))))
        m = body.modules[i]
        for slot in ACTOR_SLOT_ORDER[m.type]:
            c = m.children[slot]
            if c < 0:
                continue
            roll = rot_x(body.modules[c].rotation)
            if m.type == ModuleType.HINGE:
                rotation = roll  # as the original: the hinge's own orientation is not applied
            else:
                rotation = orientation @ rot_z(SLOT_QUARTER_TURNS[m.type][slot]) @ roll
            visit(c, position + rotation @ x, rotation)

    visit(0, np.zeros(3), np.eye(3))
    return cells


def _grid(body: Body, grid: Grid) -> tuple[np.ndarray, tuple[int, int, int]]:
    """Dense grid of module types (-1 = empty) over the bounding box, and the core's cell."""
    if grid == "to_grid":
        cells = to_grid_cells(body)
    elif grid == "grid_position":
        cells = list(enumerate(body.grid_positions()))
    else:
        raise ValueError(f"unknown descriptor grid {grid!r}; expected one of {', '.join(GRIDS)}")
    pos = np.array([p for _, p in cells])
    lo = pos.min(axis=0)
    shape = tuple(int(s) for s in pos.max(axis=0) - lo + 1)
    out = np.full(shape, -1, dtype=int)
    for (i, _), p in zip(cells, pos - lo):
        out[tuple(p)] = int(body.modules[i].type)  # a later module in the visiting order overwrites
    core = tuple(int(c) for c in -lo)
    return out, core  # type: ignore[return-value]


def _plane_symmetry(grid: np.ndarray, core: tuple[int, int, int], axis: int, num_modules: int) -> float:
    """Mirror symmetry about the plane through the core normal to `axis` (this paper's variant:
    offsets j = 1..min(c, n - 1 - c))."""
    g = np.moveaxis(grid, axis, -1)
    c = core[axis]
    n = g.shape[-1]
    on_plane = int(np.count_nonzero(g[..., c] >= 0))
    off_plane = num_modules - on_plane
    if off_plane == 0:
        return 0.0
    symmetric = 0
    for j in range(1, min(c, n - 1 - c) + 1):
        up, down = g[..., c + j], g[..., c - j]
        symmetric += 2 * int(np.count_nonzero((up >= 0) & (up == down)))
    return symmetric / off_plane


def descriptors(body: Body, grid: Grid = "to_grid") -> Descriptors:
    """SPEC §8.2's descriptors, plus coverage, on the grid named by `grid` (module docstring)."""
    grid_, core = _grid(body, grid)
    n = body.num_modules
    bricks = [m for m in body.modules if m.type == ModuleType.BRICK]
    nb = len(bricks)
    leaf_bricks = sum(1 for m in bricks if all(c < 0 for c in m.children))
    limbs_den = nb - max(0, (nb - 2) // 3)
    full = sum(1 for m in bricks if all(c >= 0 for c in m.children))
    full += int(all(c >= 0 for c in body.modules[0].children))
    branch_den = min(max(0, (n - 2) // 3), 1 + nb)
    dims = grid_.shape
    return Descriptors(
        absolute_size=n,
        proportion=min(dims) / max(dims),
        num_bricks=nb,
        rel_num_limbs=leaf_bricks / limbs_den if limbs_den > 0 else 0.0,
        symmetry=max(_plane_symmetry(grid_, core, axis, n) for axis in (2, 1, 0)),
        branching=full / branch_den if branch_den > 0 else 0.0,
        num_hinges=body.num_hinges,
        coverage=n / float(np.prod(dims)),
    )
