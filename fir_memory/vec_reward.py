"""Fear as a reward for stable-baselines3 vector environments (needs the ``sb3`` extra)."""

from __future__ import annotations

import numpy as np

from fir_memory.memory import FearMemory
from fir_memory.schedule import CONSTANT, FearSchedule
from fir_memory.shaping import FearMode, FearShaping
from fir_memory.signal import signal_below
from fir_memory.vec_signal import VecEnv, VecEnvObs, VecEnvStepReturn, VecEnvWrapper, VecFearSignal


class VecFearReward(VecEnvWrapper):
    """Adds the fear reward to a stable-baselines3 ``VecEnv``: one memory call per vector step.

    Given a memory, it puts a :class:`~fir_memory.vec_signal.VecFearSignal` under
    itself; given none, it reads the signal already below (so that a shield or
    experience on the same env does not score the views again). The formula is
    :class:`~fir_memory.reward.FearShaping`'s. ``info`` gains ``fear``,
    ``fear_reward``, ``intrinsic_reward`` (all fear terms of the step) and
    ``extrinsic_reward``.

    Args:
        venv: the vector environment.
        memory: a fitted fear memory, or None to use the signal below.
        scale: cost of a step in a fully feared state.
        mode: "barrier" (default) or "penalty".
        tau: fear threshold below which nothing is charged.
        gamma: the agent's discount.
        death_price: cost of dying from a fully feared state; None: scale / (1 - gamma).
        max_reward: the task's largest reward, if declared (a higher price is warned about).
        schedule: multiplier by training step; ``steps`` counts env steps (``num_envs`` per vector step).
    """

    def __init__(
        self,
        venv: VecEnv,
        memory: FearMemory | None = None,
        *,
        scale: float,
        mode: FearMode = "barrier",
        tau: float = 0.0,
        gamma: float = 0.99,
        death_price: float | None = None,
        max_reward: float | None = None,
        schedule: FearSchedule = CONSTANT,
    ) -> None:
        self.shaping = FearShaping(scale, mode, tau, gamma, death_price, max_reward, schedule)
        venv, self.signal = signal_below(venv, memory, VecFearSignal, VecFearSignal, "VecFearReward")
        super().__init__(venv)
        self.memory = self.signal.memory
        self.steps = 0

    def reset(self) -> VecEnvObs:
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        signal = self.signal
        intrinsic = self.shaping.intrinsic(
            signal.fear_before, signal.fear_after, signal.terminated, self.steps
        )
        self.steps += self.num_envs
        for info, value in zip(infos, intrinsic.tolist(), strict=True):
            info["fear_reward"] = value
            info["intrinsic_reward"] = info.get("intrinsic_reward", 0.0) + value
        return obs, (rewards + intrinsic).astype(np.float32), dones, infos
