"""The episode's control and sampling schedule (SPEC §1.7), replicated step for step.

The original loop runs on `data.time`, which MuJoCo advances by `time += timestep` in float64 every
`mj_step` (every integrator). The 5 Hz checks compare that accumulated time with the last tick, so the
exact counts (e.g. 149 control calls and 151 samples in 30 s at 0.5 ms) depend on rounding; we
reproduce the arithmetic literally instead of deriving counts in closed form.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from mjxevo.config import CONTROL_PERIOD


@dataclasses.dataclass(frozen=True)
class Schedule:
    """When control and sampling happen in one episode.

    Step index i means "after i physics steps, before step i+1" (data.time = step_times[i]).

    Attributes:
      num_steps: physics steps taken in the episode.
      control_steps: (C,) step indices at which control runs (before that step).
      sample_steps: (S,) step indices at which a sample is recorded: 0, the in-loop samples, and
        num_steps for the final sample after the loop.
      control_times: (C,) data.time at each control call.
      sample_times: (S,) data.time at each sample.
    """

    duration: float
    timestep: float
    control_period: float
    num_steps: int
    control_steps: np.ndarray
    sample_steps: np.ndarray
    control_times: np.ndarray
    sample_times: np.ndarray

    @property
    def num_controls(self) -> int:
        return int(self.control_steps.shape[0])

    @property
    def num_samples(self) -> int:
        return int(self.sample_steps.shape[0])


@functools.lru_cache(maxsize=64)
def episode_schedule(duration: float, timestep: float, control_period: float = CONTROL_PERIOD) -> Schedule:
    """Replicate the original loop (SPEC §1.7) with MuJoCo's float64 time accumulation."""
    if not timestep > 0 or not duration >= 0:
        raise ValueError(f"need timestep > 0 and duration >= 0, got {timestep}, {duration}")
    duration, timestep, period = float(duration), float(timestep), float(control_period)
    time = 0.0
    step = 0
    last_control = 0.0
    last_sample = 0.0
    control_steps, control_times = [], []
    sample_steps, sample_times = [0], [0.0]  # the t = 0 sample, targets 0
    while time < duration:
        if time >= last_control + period:
            control_steps.append(step)
            control_times.append(time)
            last_control = math.floor(time / period) * period
        if time >= last_sample + period:
            sample_steps.append(step)
            sample_times.append(time)
            last_sample = int(time / period) * period
        time += timestep  # what mj_step does to data.time
        step += 1
    sample_steps.append(step)
    sample_times.append(time)
    return Schedule(
        duration,
        timestep,
        period,
        step,
        _frozen(np.array(control_steps, dtype=np.int64)),
        _frozen(np.array(sample_steps, dtype=np.int64)),
        _frozen(np.array(control_times, dtype=np.float64)),
        _frozen(np.array(sample_times, dtype=np.float64)),
    )


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)  # the schedule is cached and shared
    return a
