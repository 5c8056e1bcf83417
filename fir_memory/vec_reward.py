"""The fear reward for stable-baselines3 vector environments (needs the ``sb3`` extra)."""

from __future__ import annotations

from typing import Any, Literal

import numpy as np

from fir_memory.memory import FearMemory
from fir_memory.reward import FearShaping, check_fitted, observation_image

try:
    from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
    from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn
except ImportError as error:  # pragma: no cover - exercised only without the extra
    raise ImportError("VecFearReward needs stable-baselines3: pip install 'fir-memory[sb3]'") from error


class VecFearReward(VecEnvWrapper):
    """Adds the fear reward to a stable-baselines3 ``VecEnv``: one memory call per vector step.

    The vector env resets an env as soon as its episode ends, so the true s' of an
    ending step is ``info["terminal_observation"]``, not the returned observation;
    the fear remembered for that env then restarts from its new episode's first
    observation. Both are scored in the same batched call as the others. Wrap the
    env before ``VecTransposeImage`` (SB3 adds that one itself when the model is
    built), so that the memory sees channel-last images.

    Args:
        venv: the vector environment.
        memory: a fitted fear memory.
        scale: cost of a step in a fully feared state.
        mode: "barrier" (default) or "penalty".
        tau: fear threshold below which nothing is charged.
        gamma: the agent's discount.
    """

    def __init__(
        self,
        venv: VecEnv,
        memory: FearMemory,
        *,
        scale: float,
        mode: Literal["barrier", "penalty"] = "barrier",
        tau: float = 0.0,
        gamma: float = 0.99,
    ) -> None:
        super().__init__(venv)
        check_fitted(memory)
        self.memory = memory
        self.shaping = FearShaping(scale, mode, tau, gamma)
        self._fear: np.ndarray | None = None

    def reset(self) -> Any:
        obs = self.venv.reset()
        self._fear = np.asarray(self.memory.fear(observation_image(obs)), dtype=np.float64)
        return obs

    def step_wait(self) -> VecEnvStepReturn:
        if self._fear is None:
            raise RuntimeError("VecFearReward.step_wait was called before reset")
        obs, rewards, dones, infos = self.venv.step_wait()
        images = np.asarray(observation_image(obs))
        ended = np.flatnonzero(dones)
        batch = images
        if len(ended):
            next_images = images.copy()
            for index in ended:
                if "terminal_observation" not in infos[index]:
                    raise KeyError(
                        "an episode ended without info['terminal_observation']; "
                        "VecFearReward needs a stable-baselines3 VecEnv"
                    )
                next_images[index] = observation_image(infos[index]["terminal_observation"])
            batch = np.concatenate([next_images, images[ended]])
        fear = np.asarray(self.memory.fear(batch), dtype=np.float64)
        fear_next = fear[: self.num_envs]
        terminated = np.zeros(self.num_envs, dtype=bool)
        for index in ended:
            terminated[index] = not infos[index].get("TimeLimit.truncated", False)
        intrinsic = self.shaping.intrinsic(self._fear, fear_next, terminated)
        self._fear = fear_next.copy()
        self._fear[ended] = fear[self.num_envs :]
        for info, f, i, e in zip(
            infos, fear_next.tolist(), intrinsic.tolist(), rewards.tolist(), strict=True
        ):
            info["fear"], info["intrinsic_reward"], info["extrinsic_reward"] = f, i, e
        return obs, (rewards + intrinsic).astype(np.float32), dones, infos
