"""The decoder: CPPN genome -> body tree (SPEC §2.6)."""

from __future__ import annotations

from typing import Literal

import multineat
import numpy as np

from mjxevo.body.modules import DECODER_SLOT_ORDER, MAX_PARTS, ModuleType
from mjxevo.body.tree import Body, IntVec3, build_body

_COS = (1, 0, -1, 0)
_SIN = (0, 1, 0, -1)


def _rotate(a: np.ndarray, b: np.ndarray, quarter_turns: int) -> np.ndarray:
    """Rotate integer vector a about unit axis b by k quarter turns (Rodrigues, integer cos/sin)."""
    c, s = _COS[quarter_turns % 4], _SIN[quarter_turns % 4]
    return a * c + np.cross(b, a) * s + b * int(np.dot(b, a)) * (1 - c)


class Cppn:
    """The phenotype network of a body genome, queried per candidate cell."""

    def __init__(self, genome: multineat.Genome, rule: Literal["argmin", "argmax"]):
        if rule not in ("argmin", "argmax"):
            raise ValueError(f"unknown CPPN decision rule {rule!r}; expected 'argmin' or 'argmax'")
        self._net = multineat.NeuralNetwork()
        genome.BuildPhenotype(self._net)
        self._pick = np.argmin if rule == "argmin" else np.argmax  # first index on ties, like list.index

    def outputs(self, position: IntVec3, chain_length: int) -> np.ndarray:
        self._net.Input([1.0, float(position[0]), float(position[1]), float(position[2]), float(chain_length)])
        self._net.ActivateAllLayers()
        return np.asarray(self._net.Output(), dtype=np.float64)

    def query(self, position: IntVec3, chain_length: int) -> tuple[int, int]:
        """(type index 0 none / 1 brick / 2 hinge, orientation 0 / 1)."""
        out = self.outputs(position, chain_length)
        return int(self._pick(out[0:3])), int(self._pick(out[3:5]))


def develop(genome: multineat.Genome, rule: Literal["argmin", "argmax"] = "argmin", max_parts: int = MAX_PARTS) -> Body:
    """Breadth-first decoding with the occupancy rule of SPEC §2.6 (a cell is blocked before the query)."""
    cppn = Cppn(genome, rule)
    # Per placed module: (position, forward, up) in the decoder frame.
    frames = [(np.zeros(3, dtype=int), np.array([0, -1, 0]), np.array([0, 0, 1]))]
    parts: list[tuple[ModuleType, int, int, int]] = [(ModuleType.CORE, -1, -1, 0)]
    positions: list[IntVec3] = [(0, 0, 0)]
    chains = [0]
    occupied = {(0, 0, 0)}
    queue = [0]
    head = 0
    while head < len(queue):
        parent = queue[head]
        head += 1
        p_pos, p_fwd, p_up = frames[parent]
        for slot, k in DECODER_SLOT_ORDER[parts[parent][0]]:
            if len(parts) >= max_parts:
                break
            forward = _rotate(p_fwd, p_up, k)
            position = p_pos + forward
            key = (int(position[0]), int(position[1]), int(position[2]))
            if key in occupied:
                continue
            occupied.add(key)
            chain = chains[parent] + 1
            kind, orientation = cppn.query(key, chain)
            if kind == 0:
                continue
            up = _rotate(p_up, forward, orientation)
            parts.append((ModuleType(kind), parent, slot, orientation))
            frames.append((position, forward, up))
            positions.append(key)
            chains.append(chain)
            queue.append(len(parts) - 1)
    return build_body(parts, positions, chains)
