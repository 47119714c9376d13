"""Morphological descriptors stored per individual (SPEC §8.2), on the 3D grid frame."""

from __future__ import annotations

import dataclasses

import numpy as np

from mjxevo.body.modules import ModuleType
from mjxevo.body.tree import Body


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


def _grid(body: Body) -> tuple[np.ndarray, tuple[int, int, int]]:
    """Dense grid of module types (-1 = empty) over the bounding box, and the core's cell."""
    pos = np.array(body.grid_positions())
    lo = pos.min(axis=0)
    shape = tuple(int(s) for s in pos.max(axis=0) - lo + 1)
    grid = np.full(shape, -1, dtype=int)
    for m, p in zip(body.modules, pos - lo):
        grid[tuple(p)] = int(m.type)
    core = tuple(int(c) for c in -lo)
    return grid, core  # type: ignore[return-value]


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


def descriptors(body: Body) -> Descriptors:
    grid, core = _grid(body)
    n = body.num_modules
    bricks = [m for m in body.modules if m.type == ModuleType.BRICK]
    nb = len(bricks)
    leaf_bricks = sum(1 for m in bricks if all(c < 0 for c in m.children))
    limbs_den = nb - max(0, (nb - 2) // 3)
    full = sum(1 for m in bricks if all(c >= 0 for c in m.children))
    full += int(all(c >= 0 for c in body.modules[0].children))
    branch_den = min(max(0, (n - 2) // 3), 1 + nb)
    dims = grid.shape
    return Descriptors(
        absolute_size=n,
        proportion=min(dims) / max(dims),
        num_bricks=nb,
        rel_num_limbs=leaf_bricks / limbs_den if limbs_den > 0 else 0.0,
        symmetry=max(_plane_symmetry(grid, core, axis, n) for axis in (2, 1, 0)),
        branching=full / branch_den if branch_den > 0 else 0.0,
        num_hinges=body.num_hinges,
        coverage=n / float(np.prod(dims)),
    )
