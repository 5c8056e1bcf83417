"""Fear from experience for stable-baselines3 vector environments (needs the ``sb3`` extra)."""

from __future__ import annotations

import numpy as np

from fir_memory.errors import NotResetError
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
            raise NotResetError("VecFearExperience.step_wait was called before reset")
        obs, rewards, dones, infos = self.venv.step_wait()
        terminated = self.signal.terminated
        failed = np.zeros(self.num_envs, dtype=bool)
        if True in dones.tolist():  # a list's search costs a fraction of numpy's calls here
            for index in np.flatnonzero(dones).tolist():
                info = infos[index]
                failed[index] = self.failure(
                    info, bool(terminated[index]), float(info.get("extrinsic_reward", 0.0))
                )
        trials = [bool(info.get("shield_trial", False)) for info in infos]
        if self.recorder.step(acted, dones, failed, np.array(trials) if True in trials else None):
            self.signal.rescore()
        return obs, rewards, dones, infos
