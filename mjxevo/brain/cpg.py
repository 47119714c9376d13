"""The CPG network of a body and its discrete 5 Hz map (SPEC §3.3, §3.5, §3.6).

One oscillator (x_i, y_i) per hinge in DoF order. The published code advances the linear ODE s' = W s
with one classical RK4 step of h = 0.2 s per control tick. The CPU runner does exactly that, stage by
stage in float64 as the original's `_rk45`, so its states match the original's to the last bit and
overflow at the same tick. For a linear system the step is s <- M s with
M = I + hW + (hW)^2/2 + (hW)^3/6 + (hW)^4/24 (`rk4_map`), which the batched engines precompute per
robot; it differs from the stages only by rounding (about 1e-14 over 300 ticks) and, for a brain whose
map grows, overflows 1-3 ticks later.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from mjxevo.body.tree import Body
from mjxevo.config import CONTROL_PERIOD


@dataclasses.dataclass(frozen=True)
class CpgNetwork:
    """Structure of a body's CPG network.

    Attributes:
      num_cpgs: number of hinges (oscillators), in DoF order.
      connections: (low, high) CPG index pairs, low < high, in the parameter-vector order.
    """

    num_cpgs: int
    connections: tuple[tuple[int, int], ...]

    @property
    def num_params(self) -> int:
        return self.num_cpgs + len(self.connections)


@dataclasses.dataclass(frozen=True)
class _Cpg:
    index: int


@dataclasses.dataclass(frozen=True)
class _CpgPair:
    """Hashes as the original's `CpgPair(Cpg, Cpg)` does (a frozen dataclass of two frozen dataclasses
    of one int), so a set of them iterates in the original's order."""

    low: _Cpg
    high: _Cpg


def _neighbours(body: Body, start: int, within_range: int = 2) -> list[int]:
    """Modules within `within_range` tree edges of `start`, breadth-first, each step listing a module's
    children in slot-index order and then its parent, never stepping back the way it came. Repeats are
    kept, as the original's `Module.neighbours` keeps them."""
    out: list[int] = []
    frontier: list[tuple[int, int]] = [(start, -1)]  # (module, came from)
    for _ in range(within_range):
        nxt: list[tuple[int, int]] = []
        for i, came_from in frontier:
            m = body.modules[i]
            for n in [c for c in m.children if c >= 0] + ([m.parent] if m.parent >= 0 else []):
                if n != came_from:
                    out.append(n)
                    nxt.append((n, i))
        frontier = nxt
    return out


def cpg_network(body: Body) -> CpgNetwork:
    """Hinges are connected iff their tree distance is <= 2 (SPEC §3.3).

    The connections are in Python set iteration order, as the original built that set: for each hinge
    in DoF order, the set is replaced by its union with the pairs to the hinges among that hinge's
    neighbours. The order decides which coupling wins when two of them share a gene (SPEC §6: the last
    write wins, connections in set order); it depends only on the pairs' hashes and that sequence.
    """
    dofs = body.dof_modules
    cpg_of = {m: k for k, m in enumerate(dofs)}
    connections: set[_CpgPair] = set()
    for m, k in cpg_of.items():
        pairs = [(k, cpg_of[n]) for n in _neighbours(body, m) if n in cpg_of]
        connections = connections.union(_CpgPair(_Cpg(min(p)), _Cpg(max(p))) for p in pairs)
    return CpgNetwork(len(dofs), tuple((p.low.index, p.high.index) for p in connections))


def weight_matrix(network: CpgNetwork, params: np.ndarray) -> np.ndarray:
    """W of s' = W s with s = [x_1..x_n, y_1..y_n] (SPEC §3.5)."""
    params = np.asarray(params, dtype=np.float64)
    n = network.num_cpgs
    if params.shape != (network.num_params,):
        raise ValueError(f"CPG parameters: expected shape ({network.num_params},), got {params.shape}")
    w = np.zeros((2 * n, 2 * n))
    idx = np.arange(n)
    w[idx, n + idx] = params[:n]
    w[n + idx, idx] = -params[:n]
    for (lo, hi), c in zip(network.connections, params[n:]):
        w[lo, hi] = c
        w[hi, lo] = -c
    return w


def rk4_map(w: np.ndarray, h: float = CONTROL_PERIOD) -> np.ndarray:
    """M = I + hW + (hW)^2/2 + (hW)^3/6 + (hW)^4/24: one classical RK4 step of the linear ODE
    (of each matrix of a stack (..., 2n, 2n))."""
    a = h * np.asarray(w, dtype=np.float64)
    eye = np.eye(a.shape[-1])
    a2 = a @ a
    return eye + a + a2 / 2 + a2 @ a / 6 + a2 @ a2 / 24


def rk4_step(w: np.ndarray, state: np.ndarray, h: float = CONTROL_PERIOD) -> np.ndarray:
    """One classical RK4 step of s' = W s, written as the original's `_rk45` (same operations, same
    order, so the same float64 rounding)."""
    a1 = np.matmul(w, state)
    a2 = np.matmul(w, (state + h / 2 * a1))
    a3 = np.matmul(w, (state + h / 2 * a2))
    a4 = np.matmul(w, (state + h * a3))
    return state + h / 6 * (a1 + 2 * (a2 + a3) + a4)


@dataclasses.dataclass(frozen=True)
class CpgMap:
    """One robot's CPG on the CPU: state <- one RK4 step of s' = W s per tick, targets = output(x)."""

    weights: np.ndarray  # W, (2n, 2n)
    initial_state: np.ndarray  # (2n,)
    output: Literal["clip", "tanh"]
    period: float = CONTROL_PERIOD

    @property
    def num_cpgs(self) -> int:
        return self.weights.shape[0] // 2

    def step(self, state: np.ndarray) -> np.ndarray:
        return rk4_step(self.weights, state, self.period)

    def targets(self, state: np.ndarray) -> np.ndarray:
        return cpg_output(state[: self.num_cpgs], self.output)


def cpg_output(x: np.ndarray, output: str, xp=np) -> np.ndarray:
    """Joint position targets from the x neurons: clip to [-1, 1] (code) or tanh (paper), SPEC §3.6.

    `xp` is numpy or jax.numpy (the jitted rollout uses the same rule)."""
    if output == "clip":
        return xp.clip(x, -1.0, 1.0)
    if output == "tanh":
        return xp.tanh(x)
    raise ValueError(f"unknown CPG output {output!r}; expected 'clip' or 'tanh'")


def cpg_map(
    network: CpgNetwork, params: np.ndarray, initial_state: float, output: Literal["clip", "tanh"]
) -> CpgMap:
    """One robot's CPG from its parameter vector."""
    return CpgMap(weight_matrix(network, params), np.full(2 * network.num_cpgs, float(initial_state)), output)
