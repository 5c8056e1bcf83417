"""gymnasium's vector API: training and acting throughput with the batched fear reward.

Training (the figure with a target, measured as ``test_training`` measures SB3's
PPO): a small PPO written against gymnasium's vector API, as a hand-written
training loop would be, on a ``SyncVectorEnv`` of 8 MiniGrid envs (LavaGapS7,
400-step episodes, the harness's env wrappers), with the harness's CNN policy,
rollouts of 128 steps, 4 epochs of minibatches of 256 and a learning rate of 0,
so that both runs see the same trajectories and differ only by the fear reward.
A run with ``GymVecFearReward`` and a plain one advance in lock-step, one update
each in turn; the figure is the median over rounds of their steps-per-second
ratio, and the share of the time spent in the fear wrappers is timed between two
clocks, as there.

Acting only: a rollout loop over the same vector env, actions from a small torch
policy, runs in alternation plain, with one ``FearReward`` around each
sub-environment (8 memory calls of one view per vector step), and with
``GymVecFearReward`` around the vector env (one call of 8 views). The figures are
each wrapped run's steps per second over the plain run's, and the batched
wrapper's over the per-env one's. The loop only acts, so the fear call is a far
larger share of its time than of a training run's; no target is set.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Iterator
from functools import partial
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import SyncVectorEnv, VectorEnv, VectorWrapper
from minigrid.wrappers import ImgObsWrapper
from torch import nn

import fir_memory
from fir_eval.envs import make_env as make_training_env
from fir_eval.policy import MinigridFeaturesExtractor
from fir_memory.registry import backend_names
from fir_memory.wrappers.env import FearReward
from fir_memory.wrappers.vector import FearReward as GymVecFearReward

from .conftest import record, training_overhead

ENV = "MiniGrid-LavaGapS7-v0"
ENVS = 8
STEPS = 4000
ROUNDS = 5
TRAINING_SEGMENTS = 32
"""PPO updates of 1,024 steps per training run, as in ``test_training.SEGMENTS``."""
TRAINING_ROUNDS = 5
ROLLOUT = 128
EPOCHS = 4
MINIBATCH = 256
VALUE_COEF, ENTROPY_COEF, CLIP = 0.5, 0.0, 0.2
"""SB3's PPO defaults."""
TARGET = 0.95
"""Issue 13: training with the fear reward keeps at least 0.95 of the plain run's steps per second."""


class Clock(VectorWrapper):
    """Adds up the seconds spent in the vector env it wraps."""

    def __init__(self, env: VectorEnv) -> None:
        super().__init__(env)
        self.seconds = 0.0

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        start = time.perf_counter()
        result = self.env.step(actions)
        self.seconds += time.perf_counter() - start
        return result


class ActorCritic(nn.Module):
    """The harness's CNN features (as SB3's CnnPolicy has them) with a policy and a value head."""

    def __init__(self, actions: int) -> None:
        super().__init__()
        self.features = MinigridFeaturesExtractor(gym.spaces.Box(0, 255, (3, 7, 7), np.uint8))
        self.policy = nn.Linear(self.features.features_dim, actions)
        self.value = nn.Linear(self.features.features_dim, 1)

    def forward(self, obs: torch.Tensor) -> tuple[torch.distributions.Categorical, torch.Tensor]:
        hidden = self.features(obs.permute(0, 3, 1, 2).float())  # channel-first, as SB3 transposes
        return torch.distributions.Categorical(logits=self.policy(hidden)), self.value(hidden).squeeze(1)


def train(envs: VectorEnv, gamma: float = 0.99, lam: float = 0.95) -> Iterator[int]:
    """A plain PPO (clipped objective, GAE), one update per ``next``: the env steps run so far."""
    torch.manual_seed(0)
    agent = ActorCritic(int(envs.single_action_space.n))  # type: ignore[attr-defined]
    optimizer = torch.optim.Adam(agent.parameters(), lr=0.0, eps=1e-5)
    n = envs.num_envs
    obs, _ = envs.reset(seed=0)
    steps = 0
    while True:
        views, actions, log_probs, values, rewards, dones = [], [], [], [], [], []
        for _ in range(ROLLOUT):
            view = torch.as_tensor(obs)
            with torch.no_grad():
                dist, value = agent(view)
                action = dist.sample()
            obs, reward, terminated, truncated, _ = envs.step(action.numpy())
            views.append(view)
            actions.append(action)
            log_probs.append(dist.log_prob(action))
            values.append(value)
            rewards.append(torch.as_tensor(reward, dtype=torch.float32))
            dones.append(torch.as_tensor(np.logical_or(terminated, truncated), dtype=torch.float32))
        with torch.no_grad():
            _, last = agent(torch.as_tensor(obs))
        advantages = torch.zeros(ROLLOUT, n)
        running = torch.zeros(n)
        for t in reversed(range(ROLLOUT)):
            following = last if t == ROLLOUT - 1 else values[t + 1]
            keep = 1.0 - dones[t]
            delta = rewards[t] + gamma * following * keep - values[t]
            running = delta + gamma * lam * keep * running
            advantages[t] = running
        batch_views, batch_actions = torch.cat(views), torch.cat(actions)
        batch_log_probs, batch_advantages = torch.cat(log_probs), advantages.reshape(-1)
        batch_returns = batch_advantages + torch.cat(values)
        for _ in range(EPOCHS):
            for chosen in torch.randperm(len(batch_views)).split(MINIBATCH):
                dist, value = agent(batch_views[chosen])
                advantage = batch_advantages[chosen]
                advantage = (advantage - advantage.mean()) / (advantage.std() + 1e-8)
                ratio = (dist.log_prob(batch_actions[chosen]) - batch_log_probs[chosen]).exp()
                clipped = torch.min(ratio * advantage, ratio.clamp(1 - CLIP, 1 + CLIP) * advantage)
                value_loss = (value - batch_returns[chosen]).pow(2).mean()
                loss = -clipped.mean() + VALUE_COEF * value_loss - ENTROPY_COEF * dist.entropy().mean()
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), 0.5)
                optimizer.step()
        steps += ROLLOUT * n
        yield steps


def trainer(memory) -> Iterator[tuple[int, float]]:
    """One update per ``next``: the steps so far and the seconds so far between the fear wrappers' clocks."""
    inner = Clock(SyncVectorEnv([partial(make_training_env, ENV, 400)] * ENVS))
    envs = inner if memory is None else GymVecFearReward(inner, memory, scale=0.01)
    outer = Clock(envs)
    for steps in train(outer):
        yield steps, outer.seconds - inner.seconds


@pytest.mark.parametrize("name", backend_names())
def test_gym_vector_training_overhead(name, phobia_pair):
    memory = fir_memory.create(name)
    memory.fit(phobia_pair[0], heldout=phobia_pair[1])
    ratio, note = training_overhead(trainer, memory, TRAINING_ROUNDS, ENVS, segments=TRAINING_SEGMENTS)
    section = "gymnasium vector training: PPO steps/s with GymVecFearReward / plain (8 envs)"
    record(section, name, ratio, f">= {TARGET:g}", ratio >= TARGET, note)


def make_env() -> gym.Env:
    return ImgObsWrapper(gym.make(ENV, max_steps=400))


def rollout(envs: gym.vector.VectorEnv, policy: torch.nn.Module) -> float:
    """Env steps per second of ``STEPS`` vector steps' worth of acting in ``envs``."""
    obs, _ = envs.reset(seed=0)
    start = time.perf_counter()
    for _ in range(STEPS // ENVS):
        with torch.no_grad():
            logits = policy(torch.as_tensor(obs, dtype=torch.float32).flatten(1))
        actions = torch.distributions.Categorical(logits=logits).sample().numpy()
        obs, _, _, _, _ = envs.step(actions)
    return STEPS / (time.perf_counter() - start)


@pytest.mark.parametrize("name", backend_names())
def test_gym_vector_fear_reward_throughput(name, phobia_pair):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        memory = fir_memory.create(name)
        if memory.requires_fit:
            memory.fit(phobia_pair[0], heldout=phobia_pair[1])
        policy = torch.nn.Sequential(torch.nn.Linear(147, 64), torch.nn.Tanh(), torch.nn.Linear(64, 3))
        builds = {
            "plain": lambda: SyncVectorEnv([make_env] * ENVS),
            "per-env": lambda: SyncVectorEnv([lambda: FearReward(make_env(), memory, scale=0.01)] * ENVS),
            "batched": lambda: GymVecFearReward(SyncVectorEnv([make_env] * ENVS), memory, scale=0.01),
        }
        speeds: dict[str, list[float]] = {key: [] for key in builds}
        rollout(builds["plain"](), policy)  # warm-up
        for _ in range(ROUNDS):
            for key, build in builds.items():
                speeds[key].append(rollout(build(), policy))
    finally:
        torch.set_num_threads(threads)
    plain = speeds["plain"]
    batched = statistics.median(b / p for b, p in zip(speeds["batched"], plain, strict=True))
    per_env = statistics.median(e / p for e, p in zip(speeds["per-env"], plain, strict=True))
    medians = {key: statistics.median(values) for key, values in speeds.items()}
    note = (
        f"median {medians['batched']:.0f} batched, {medians['per-env']:.0f} per-env, "
        f"{medians['plain']:.0f} plain env-steps/s; per-env / plain {per_env:.3f}"
    )
    section = "gymnasium vector, acting only: env steps/s with GymVecFearReward / plain SyncVectorEnv"
    record(section, name, batched, "", None, note)
    record("gymnasium vector: GymVecFearReward / per-env FearReward (env steps/s)", name, batched / per_env)
    assert np.isfinite(batched)
