"""The brain genotype: a flat array over a 22 x 22 grid of CPG genes (SPEC §3.1-3.4, §3.7, §6).

Row r holds 14 genes: gene 0 is the internal weight of a hinge in that 2D cell, genes 1-13 are
coupling weights selected by the 2D offset to the partner hinge. Genes are never clipped.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mjxevo.body.tree import Body, IntVec3
from mjxevo.brain.cpg import CpgNetwork, cpg_network

GRID_SIZE = 22
NUM_ROWS = GRID_SIZE * GRID_SIZE - 1  # 483
GENES_PER_ROW = 14
GENOTYPE_LENGTH = NUM_ROWS * GENES_PER_ROW  # 6762

MUTATION_PROBABILITY = 0.8
MUTATION_SIGMA = 0.5

# (dx, dy) -> slot (SPEC §3.4): the 12 neighbour offsets with |dx| + |dy| <= 2, then "same cell".
SLOT_OFFSETS = ((1, 0), (1, 1), (0, 1), (-1, 0), (-1, -1), (0, -1), (-1, 1), (1, -1), (2, 0), (0, 2), (-2, 0), (0, -2), (0, 0))
SLOT_OF_OFFSET = {off: k + 1 for k, off in enumerate(SLOT_OFFSETS)}


def row_index(grid_position: IntVec3) -> int:
    """r = int(x + y*22 + 22^2/2) = x + 22y + 242; z is dropped (SPEC §3.2)."""
    x, y = grid_position[0], grid_position[1]
    r = int(x + y * GRID_SIZE + GRID_SIZE**2 / 2)
    if not 0 <= r < NUM_ROWS:
        raise ValueError(f"grid position {grid_position} maps to row {r}, outside 0..{NUM_ROWS - 1}")
    return r


def coupling_slot(offset: tuple[int, int]) -> int:
    try:
        return SLOT_OF_OFFSET[(int(offset[0]), int(offset[1]))]
    except KeyError:
        raise ValueError(f"no coupling gene for 2D offset {offset}: hinges are not neighbours") from None


@dataclasses.dataclass(frozen=True)
class BrainLayout:
    """Where each CPG parameter of one body lives in the genotype.

    `gene_indices[k]` is the flat genotype index of parameter k: internal weights in DoF order, then
    couplings in `network.connections` order.
    """

    network: CpgNetwork
    rows: tuple[int, ...]  # row index of each hinge, DoF order
    gene_indices: np.ndarray  # (num_params,) int

    @property
    def num_params(self) -> int:
        return self.network.num_params


def brain_layout(body: Body) -> BrainLayout:
    network = cpg_network(body)
    positions = [body.grid_position(i) for i in body.dof_modules]
    rows = [row_index(p) for p in positions]
    genes = [r * GENES_PER_ROW for r in rows]
    for lo, hi in network.connections:
        dx = positions[lo][0] - positions[hi][0]
        dy = positions[lo][1] - positions[hi][1]
        genes.append(max(rows[hi], rows[lo]) * GENES_PER_ROW + coupling_slot((dx, dy)))
    return BrainLayout(network, tuple(rows), np.asarray(genes, dtype=np.int64))


def _check_genotype(genotype: np.ndarray) -> np.ndarray:
    genotype = np.asarray(genotype, dtype=np.float64)
    if genotype.shape != (GENOTYPE_LENGTH,):
        raise ValueError(f"brain genotype: expected shape ({GENOTYPE_LENGTH},), got {genotype.shape}")
    return genotype


def extract_params(layout: BrainLayout, genotype: np.ndarray) -> np.ndarray:
    """The learner's CPG parameter vector read from the genotype (SPEC §3.4)."""
    return _check_genotype(genotype)[layout.gene_indices]


def write_back(layout: BrainLayout, genotype: np.ndarray, params: np.ndarray) -> np.ndarray:
    """Lamarckian write-back into a copy (SPEC §6): same genes as read; on a shared gene the last
    write wins (internal weights in DoF order, then connections)."""
    out = _check_genotype(genotype).copy()
    params = np.asarray(params, dtype=np.float64)
    if params.shape != (layout.num_params,):
        raise ValueError(f"CPG parameters: expected shape ({layout.num_params},), got {params.shape}")
    for gene, value in zip(layout.gene_indices, params):  # explicit order: numpy leaves repeats unspecified
        out[gene] = value
    return out


def random_genotype(rng: np.random.Generator) -> np.ndarray:
    """I.i.d. N(0, 1) genes (SPEC §3.1)."""
    return rng.standard_normal(GENOTYPE_LENGTH)


def original_random_genotype(seed: int) -> np.ndarray:
    """As the original: numpy PCG64 seeded with `random.randint(0, 2**63)` of the run's Random."""
    return random_genotype(np.random.Generator(np.random.PCG64(seed)))


def crossover(parent1: np.ndarray, parent2: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Uniform crossover: gene from parent 2 where u > 0.5, else parent 1 (SPEC §3.7)."""
    p1, p2 = _check_genotype(parent1), _check_genotype(parent2)
    return np.where(rng.random(GENOTYPE_LENGTH) > 0.5, p2, p1)


def mutate(genotype: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Every gene independently, with probability 0.8, gets N(0, 0.5) added (SPEC §3.7); no clipping."""
    g = _check_genotype(genotype)
    mask = rng.random(GENOTYPE_LENGTH) < MUTATION_PROBABILITY
    return g + mask * rng.normal(0.0, MUTATION_SIGMA, GENOTYPE_LENGTH)
