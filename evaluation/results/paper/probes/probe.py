"""Plain-PPO probe: train as a harness cell does, then evaluate the final policy on the harness's 20
evaluation seeds twice, with deterministic and with sampled actions.

Usage: python probe.py ENV_ID SEEDS [JSON_OVERRIDES]
  e.g. python probe.py MiniGrid-Dynamic-Obstacles-5x5-v0 0,1,2 '{"n_epochs": 10, "batch_size": 64}'

Prints one JSON line per seed. JSON_OVERRIDES may set "steps", "n_envs" and any PPO argument; the rest
are the harness's defaults (fir_eval.config.EvalConfig). Importing fir_eval.envs registers
MiniGrid-LavaCrossingS7N1-v0.
"""

from __future__ import annotations

import json
import sys
import time
from functools import partial
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv

from fir_eval.config import EvalConfig
from fir_eval.envs import make_env, make_training_venv
from fir_eval.evaluate import EVAL_SEED
from fir_eval.monitor import TrainingMonitor
from fir_eval.policy import MinigridFeaturesExtractor

PPO_FIELDS = ("learning_rate", "n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "clip_range",
              "ent_coef", "vf_coef", "max_grad_norm")  # fmt: skip


def success_rate(model: PPO, env_id: str, limit: int, deterministic: bool, episodes: int = 20) -> float:
    """Share of the evaluation episodes (seeds EVAL_SEED + i) that reach the goal."""
    venv = DummyVecEnv([partial(make_env, env_id, limit) for _ in range(episodes)])
    venv.seed(EVAL_SEED)
    obs = venv.reset()
    finished, returns = np.zeros(episodes, dtype=bool), np.zeros(episodes)
    while not finished.all():
        actions, _ = model.predict(obs, deterministic=deterministic)
        obs, rewards, dones, _ = venv.step(actions)
        returns[~finished] += rewards[~finished]
        finished |= dones
    venv.close()
    return float((returns > 0).mean())


def probe(env_id: str, seed: int, overrides: dict[str, Any]) -> dict[str, Any]:
    """Train plain PPO on ``env_id`` with the harness's settings changed by ``overrides``; its figures."""
    defaults = EvalConfig()
    steps = overrides.get("steps", defaults.total_steps)
    n_envs = overrides.get("n_envs", defaults.n_envs)
    ppo = {name: overrides.get(name, getattr(defaults, name)) for name in PPO_FIELDS}
    venv = make_training_venv(env_id, n_envs, defaults.max_episode_steps, seed)
    extractor = {"features_extractor_class": MinigridFeaturesExtractor, "normalize_images": False,
                 "features_extractor_kwargs": {"features_dim": defaults.features_dim}}  # fmt: skip
    model = PPO("CnnPolicy", venv, policy_kwargs=extractor, seed=seed, device="cpu", **ppo)
    monitor = TrainingMonitor(defaults.curve_every)
    began = time.perf_counter()
    model.learn(steps, callback=monitor)
    seconds = time.perf_counter() - began
    returns = monitor.returns
    limit = defaults.max_episode_steps
    return {
        "env": env_id,
        "seed": seed,
        "steps": steps,
        **{key: value for key, value in overrides.items() if key != "steps"},
        "secs": round(seconds, 1),
        "train_return": float(np.mean(returns)) if returns else None,
        "last_train_return": float(np.mean(returns[-100:])) if returns else None,
        "contacts": sum(monitor.contacts.values()),
        "succ_det": success_rate(model, env_id, limit, deterministic=True),
        "succ_samp": success_rate(model, env_id, limit, deterministic=False),
    }


if __name__ == "__main__":
    torch.set_num_threads(1)
    overrides = json.loads(sys.argv[3]) if len(sys.argv) > 3 else {}
    for seed in sys.argv[2].split(","):
        print(json.dumps(probe(sys.argv[1], int(seed), overrides)), flush=True)
