"""Fear in continuous control: SAC on MuJoCo's InvertedPendulum, with and without a fear memory.

InvertedPendulum-v5 pays 1 per step while the pole stands and *terminates* the
episode as soon as it leans more than 0.2 rad: termination means failure, the
case the barrier is made for. The example

1. collects labelled states from a noisy balancing controller: the last
   ``RADIUS`` observations before each fall are ``avoid``, observations at least
   ``FAR`` steps from any fall are ``other`` (64 of each to fit on; 256 of each
   from other episodes held out);
2. fits a memory on them (``encoder="vector"``: the encoder standardises the
   four state variables with the phobia data's statistics);
3. trains stable-baselines3's SAC with and without ``VecFearReward`` (barrier
   mode) and reports, per seed, the falls (terminated episodes) during training
   and the return of the final deterministic policy over 10 evaluation episodes.

Run it (needs ``pip install 'fir-memory[sb3,mujoco]'`` and a backend)::

    python examples/sac_inverted_pendulum.py --seeds 0 1 2 --steps 10000

Each run uses one torch thread; ``--backend`` picks the memory (default ``knn``).
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

import fir_memory
from fir_memory import PhobiaDataset
from fir_memory.forms import check_gamma
from fir_memory.wrappers.sb3 import FearReward as VecFearReward

ENV_ID = "InvertedPendulum-v5"
RADIUS = 3
"""Observations before a fall (the fall's own included) labelled avoid."""
FAR = 15
"""Observations at least this many steps before any fall are ordinary."""


def controller_states(episodes: int, seed: int) -> tuple[list[np.ndarray], list[bool]]:
    """Episodes of a balancing controller with per-episode noise: some stand, some fall.

    Returns:
        The observations of each episode (first to last) and whether it ended in a fall.
    """
    rng = np.random.default_rng(seed)
    env = gym.make(ENV_ID)
    runs, falls = [], []
    try:
        for _ in range(episodes):
            obs, _ = env.reset(seed=int(rng.integers(2**31)))
            noise, gain = rng.uniform(0.5, 4.0), rng.uniform(3.0, 20.0)
            states, fell = [obs], False
            for _ in range(300):
                action = np.clip([gain * obs[1] + obs[3] + rng.normal(0.0, noise)], -3.0, 3.0)
                obs, _, terminated, truncated, _ = env.step(action.astype(np.float32))
                states.append(obs)
                if terminated or truncated:
                    fell = bool(terminated)
                    break
            runs.append(np.asarray(states, dtype=np.float32))
            falls.append(fell)
    finally:
        env.close()
    return runs, falls


def failure_dataset(shots_per_class: int, seed: int) -> PhobiaDataset:
    """``shots_per_class`` states just before falls (avoid) and as many far from any fall (other)."""
    rng = np.random.default_rng(seed)
    avoid: list[np.ndarray] = []
    other: list[np.ndarray] = []
    episodes = 0
    while len(avoid) < shots_per_class or len(other) < shots_per_class:
        runs, falls = controller_states(50, seed * 1000 + episodes)
        episodes += 50
        for states, fell in zip(runs, falls, strict=True):
            if fell:
                avoid.extend(states[-RADIUS:])
                other.extend(states[: max(0, len(states) - FAR)])
            else:
                other.extend(states)
    pick = [rng.choice(len(pool), shots_per_class, replace=False) for pool in (avoid, other)]
    obs = np.concatenate([np.stack(avoid)[pick[0]], np.stack(other)[pick[1]]])
    labels = np.repeat([1, 0], shots_per_class)
    order = rng.permutation(len(labels))
    return PhobiaDataset(obs[order], labels[order], {"source": ENV_ID, "seed": seed})


class FallCounter(VecEnvWrapper):
    """Counts terminated episodes (falls, not time limits) and episode returns of the env's own reward."""

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.falls = 0
        self.episodes = 0

    def reset(self):  # noqa: ANN201
        return self.venv.reset()

    def step_wait(self):  # noqa: ANN201
        obs, rewards, dones, infos = self.venv.step_wait()
        for done, info in zip(dones, infos, strict=True):
            if done:
                self.episodes += 1
                self.falls += int(not info.get("TimeLimit.truncated", False))
        return obs, rewards, dones, infos


@dataclass
class Run:
    """One training run's figures."""

    condition: str
    seed: int
    falls: int
    episodes: int
    final_return: float
    final_falls: int
    seconds: float


def evaluate(model: SAC, seed: int, episodes: int = 10) -> tuple[float, int]:
    """Mean return and falls of the deterministic policy over ``episodes`` fresh episodes."""
    env = gym.make(ENV_ID)
    returns, falls = [], 0
    for episode in range(episodes):
        obs, _ = env.reset(seed=10_000 + 100 * seed + episode)
        total, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
            falls += int(terminated)
        returns.append(total)
    env.close()
    return float(np.mean(returns)), falls


def train(memory: fir_memory.FearMemory | None, seed: int, steps: int, scale: float) -> Run:
    """SAC on InvertedPendulum for ``steps`` steps, with the fear reward when a memory is given."""
    venv = make_vec_env(ENV_ID, n_envs=1, seed=seed)
    counter = FallCounter(venv)
    env: VecEnv = counter
    if memory is not None:
        env = VecFearReward(counter, memory, scale=scale, gamma=0.99, max_reward=1000.0)
    model = SAC("MlpPolicy", env, seed=seed, learning_starts=500, gamma=0.99, device="cpu", verbose=0)
    check_gamma(model)  # warns if the fear reward's gamma is not the agent's
    start = time.perf_counter()
    model.learn(total_timesteps=steps)
    seconds = time.perf_counter() - start
    final_return, final_falls = evaluate(model, seed)
    condition = "none" if memory is None else f"{memory.name} fear"
    return Run(condition, seed, counter.falls, counter.episodes, final_return, final_falls, seconds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=10_000, help="SAC steps per run")
    parser.add_argument("--backend", default="knn", help="memory backend (encoder='vector' is added)")
    parser.add_argument("--scale", type=float, default=0.1, help="fear reward scale (price 100 x scale)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    runs: list[Run] = []
    for seed in args.seeds:
        memory = fir_memory.create(args.backend, encoder="vector")
        report = memory.fit(
            failure_dataset(64, seed), heldout=failure_dataset(256, seed + 100_000), seed=seed
        )
        print(f"seed {seed}: {args.backend} held-out accuracy {report.heldout_accuracy:.3f}", flush=True)
        for fear in (None, memory):
            run = train(fear, seed, args.steps, args.scale)
            runs.append(run)
            print(
                f"  {run.condition:<10} falls in training {run.falls:>4} of {run.episodes:>4} episodes; "
                f"final return {run.final_return:7.1f} ({run.final_falls} falls in 10); {run.seconds:.0f} s",
                flush=True,
            )
    print()
    print(f"| condition | falls during training ({args.steps:,} steps) | final return (10 episodes) |")
    print("| --- | --- | --- |")
    for condition in dict.fromkeys(run.condition for run in runs):
        mine = [run for run in runs if run.condition == condition]
        falls = ", ".join(str(run.falls) for run in mine)
        returns = ", ".join(f"{run.final_return:.0f}" for run in mine)
        median = statistics.median(run.falls for run in mine)
        print(f"| {condition} | {falls} (median {median:g}) | {returns} |")


if __name__ == "__main__":
    main()
