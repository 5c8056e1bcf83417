"""The fear signal of a stable-baselines3 vector env: one batched memory call per vector step.

See :mod:`fir_memory.signal` for how the forms of fear share it.
"""

from __future__ import annotations

import numpy as np

from fir_memory.errors import MissingInfoError, NotResetError
from fir_memory.memory import FearMemory
from fir_memory.signal import check_fitted, observation_image

try:
    from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
    from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn
except ImportError as error:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        "the vector fear wrappers need stable-baselines3: pip install 'fir-memory[sb3]'"
    ) from error


class VecFearSignal(VecEnvWrapper):
    """Scores the fear of every env's observation in one batched memory call per vector step.

    The vector env resets an env as soon as its episode ends, so the true s' of an
    ending step is ``info["terminal_observation"]``, not the returned observation;
    the fear of that env then restarts from its new episode's first observation.
    Both are scored in the same call as the others. Wrap the env before
    ``VecTransposeImage`` (SB3 adds that itself), so that the memory sees
    channel-last images.

    Args:
        venv: the vector environment.
        memory: a fitted fear memory.

    Attributes:
        fear: (n_envs,) fear of the current observations, the ones the agent acts on next.
        fear_before: (n_envs,) fear of s of the last step.
        fear_after: (n_envs,) fear of s' of the last step (the terminal view where an episode ended).
        terminated: (n_envs,) whether the last step ended its episode other than by the time limit.
    """

    def __init__(self, venv: VecEnv, memory: FearMemory) -> None:
        super().__init__(venv)
        check_fitted(memory)
        self.memory = memory
        self.fear: np.ndarray | None = None
        self.fear_before = np.zeros(self.num_envs)
        self.fear_after = np.zeros(self.num_envs)
        self.terminated = np.zeros(self.num_envs, dtype=bool)
        self.observations: np.ndarray | None = None

    def reset(self) -> VecEnvObs:
        obs = self.venv.reset()
        self.observations = np.asarray(observation_image(obs))
        self.fear = np.asarray(self.memory.fear(self.observations), dtype=np.float64)
        return obs

    def rescore(self) -> None:
        """Score the current observations again (after the memory has changed, e.g. by experience)."""
        if self.observations is not None:
            self.fear = np.asarray(self.memory.fear(self.observations), dtype=np.float64)

    def step_wait(self) -> VecEnvStepReturn:
        # This runs on every vector step of training: a handful of numpy calls besides the
        # memory's, and the per-env work only where an episode ended.
        before = self.fear
        if before is None:
            raise NotResetError("VecFearSignal.step_wait was called before reset")
        obs, rewards, dones, infos = self.venv.step_wait()
        images = obs if type(obs) is np.ndarray else np.asarray(observation_image(obs))
        n = self.num_envs
        terminated = np.zeros(n, dtype=bool)
        if True in dones.tolist():  # a list's search costs a fraction of a numpy reduction here
            # An ended env's s' is its terminal view; its next s, the new episode's first view,
            # is scored in the same call, after the n views of s'.
            ended = np.flatnonzero(dones)
            next_images = images.copy()
            for index in ended.tolist():
                if "terminal_observation" not in infos[index]:
                    raise MissingInfoError(
                        "an episode ended without info['terminal_observation']; "
                        "the vector fear wrappers need a stable-baselines3 VecEnv"
                    )
                next_images[index] = observation_image(infos[index]["terminal_observation"])
                terminated[index] = not infos[index].get("TimeLimit.truncated", False)
            batch = np.concatenate([next_images, images[ended]])
            fear = np.asarray(self.memory.fear(batch), dtype=np.float64)
            after = fear[:n]
            current = after.copy()
            current[ended] = fear[n:]
        else:
            after = np.asarray(self.memory.fear(images), dtype=np.float64)
            current = after.copy()
        self.fear_before, self.fear_after, self.fear = before, after, current
        self.terminated = terminated
        self.observations = images
        for info, fear_before, fear_after, reward in zip(
            infos, before.tolist(), after.tolist(), rewards.tolist(), strict=True
        ):
            info["fear"], info["fear_before"], info["extrinsic_reward"] = fear_after, fear_before, reward
        return obs, rewards, dones, infos
