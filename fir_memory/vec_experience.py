"""Fear from experience for stable-baselines3 vector environments (needs the ``sb3`` extra)."""

from __future__ import annotations

import numpy as np

from fir_memory.experience import ExperienceRecorder, ExperienceSettings, FailurePredicate, default_failure
from fir_memory.memory import FearMemory
from fir_memory.signal import signal_below
from fir_memory.vec_signal import VecEnv, VecEnvObs, VecEnvStepReturn, VecEnvWrapper, VecFearSignal


class VecFearExperience(VecEnvWrapper):
    """Writes every env's failures into the memory its signal reads (see :mod:`fir_memory.experience`).

    The views acted from are the signal's current observations, so this wrapper
    scores nothing itself except after a write, when the current views are scored
    again so that a shield above acts on what the memory now knows.

    Args:
        venv: the vector environment.
        memory: a memory to learn into; None to use the signal below.
        settings: the :class:`~fir_memory.experience.ExperienceSettings`.
        failure: decides whether an ending step failed (default: a hazard contact, or a
            termination with extrinsic reward <= 0).
        seed: seeds the reservoir.
    """

    def __init__(
        self,
        venv: VecEnv,
        memory: FearMemory | None = None,
        *,
        settings: ExperienceSettings | None = None,
        failure: FailurePredicate = default_failure,
        seed: int = 0,
    ) -> None:
        venv, self.signal = signal_below(venv, memory, VecFearSignal, VecFearSignal, "VecFearExperience")
        super().__init__(venv)
        self.failure = failure
        self.recorder = ExperienceRecorder(
            self.signal.memory, self.num_envs, settings or ExperienceSettings(), seed
        )

    def reset(self) -> VecEnvObs:
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        acted = self.signal.observations
        if acted is None:
            raise RuntimeError("VecFearExperience.step_wait was called before reset")
        obs, rewards, dones, infos = self.venv.step_wait()
        terminated = self.signal.terminated
        failed = np.zeros(self.num_envs, dtype=bool)
        for index in np.flatnonzero(dones):
            info = infos[index]
            failed[index] = self.failure(
                info, bool(terminated[index]), float(info.get("extrinsic_reward", 0.0))
            )
        trials = np.fromiter((info.get("shield_trial", False) for info in infos), bool, self.num_envs)
        if self.recorder.step(acted, dones, failed, trials if trials.any() else None):
            self.signal.rescore()
        return obs, rewards, dones, infos
