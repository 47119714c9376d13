"""MuJoCo Warp: k physics steps in one FFI call.

`mjx.step` on MuJoCo Warp is one FFI call a step. Each call runs a Python callback on the host that
reads ~400 buffer pointers and launches one CUDA graph, so a small batch's step costs the same at 256
and 1,024 episodes (H100, 19-hinge template: about 1.5 ms a step). `steps(k)` is that call with
`mjwarp.step` run k times inside it: one callback and one graph launch for k steps.

MJX generates its Warp FFI wrapper (`mujoco.mjx.warp.forward`: a shim that rebuilds MuJoCo Warp's
Model and Data from the FFI's buffers, then calls `mjwarp.step` once). `steps(k)` is that generated code
with the single call made a loop, built from its source, so it marshals exactly what `mjx.step` does.
If a MuJoCo release changes that code, the build fails with a message instead of guessing.
"""

from __future__ import annotations

import functools
import inspect
from typing import Callable

import jax
from mujoco import mjx

_CALL = "  mjwarp.step(_m, _d)\n"


def _patched(src: str, old: str, new: str, what: str) -> str:
    if src.count(old) != 1:
        raise RuntimeError(f"mjxevo.sim.warp_steps: mujoco.mjx.warp.forward's generated {what} changed "
                           f"(expected {old.strip()!r} once); run with steps_per_call 1")
    return src.replace(old, new)


@functools.cache
def steps(k: int) -> Callable[[mjx.Model, mjx.Data], mjx.Data]:
    """`mjx.step` applied k times, as one MuJoCo Warp FFI call (vmappable like `mjx.step`)."""
    if k < 1:
        raise ValueError(f"steps: k must be >= 1, got {k}")
    from mujoco.mjx.warp import ffi
    from mujoco.mjx.warp import forward as generated

    shim = inspect.getsource(generated._step_shim)
    shim = _patched(shim, "def _step_shim(", f"def _step{k}_shim(", "step shim")
    shim = _patched(shim, _CALL, f"  for _ in range({k}):\n  " + _CALL, "step shim")
    impl = inspect.getsource(generated._step_jax_impl)
    impl = _patched(impl, "def _step_jax_impl(", f"def _step{k}_jax_impl(", "step wrapper")
    impl = _patched(impl, "      _step_shim,\n", f"      _step{k}_shim,\n", "step wrapper")
    namespace = dict(vars(generated))
    exec(compile(shim + "\n" + impl, f"<mjxevo warp_steps k={k}>", "exec", dont_inherit=True), namespace)
    # dont_inherit: this module's `from __future__ import annotations` would turn the shim's
    # annotations into strings, and Warp reads them as types to marshal the buffers.
    jax_impl = namespace[f"_step{k}_jax_impl"]

    @jax.custom_batching.custom_vmap
    @ffi.marshal_jax_warp_callable
    def step_k(m: mjx.Model, d: mjx.Data) -> mjx.Data:
        return jax_impl(m, d)

    @step_k.def_vmap
    @ffi.marshal_custom_vmap
    def step_k_vmap(unused_axis_size, is_batched, m, d):
        return step_k(m, d), is_batched[1]

    return step_k
