"""Settings of one evaluation cell, and the presets.

:class:`EvalConfig` holds everything that decides a cell's result other than its
three grid coordinates (condition, environment, seed); with those it describes a
run completely. A preset is such a config plus the seeds to run.

EvalConfig is a :class:`fir_memory.settings.Settings` like every settings class of
the library: its fields are checked against their type hints, and the fear
reward's fields by the rules the fear reward itself applies
(:func:`fir_memory.forms.shaping.check_fear_reward`), so that each rule is written once.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

from fir_memory.errors import ConfigError
from fir_memory.forms.shaping import FearMode, check_fear_reward
from fir_memory.minigrid.codes import hazard_names
from fir_memory.minigrid.collection import TRANSFER_ENVS
from fir_memory.settings import Settings, require

__all__ = ["PRESETS", "TRANSFER_ENVS", "EvalConfig", "Preset", "short_env_name"]


POSITIVE_FIELDS = (
    "total_steps", "n_envs", "max_episode_steps", "shots_per_class", "heldout_per_class",
    "transfer_samples", "n_steps", "batch_size", "n_epochs", "features_dim", "eval_episodes",
    "curve_every",
)  # fmt: skip
"""The integer fields of :class:`EvalConfig` that must be at least 1."""


@dataclass(frozen=True)
class EvalConfig(Settings):
    """Everything a cell does besides its condition, environment and seed."""

    total_steps: int = 20_000
    """Environment steps of PPO training."""
    n_envs: int = 8
    """Vector environments PPO collects from."""
    max_episode_steps: int = 400
    """Episode length limit (truncation)."""
    shots_per_class: int = 64
    """Phobia examples per class the memory is fitted on (Empty rooms only)."""
    heldout_per_class: int = 256
    """Held-out phobia examples per class (fresh rooms) for the memory's own accuracy."""
    transfer_samples: int = 1000
    """Labelled observations of the cell's environment for the memory's transfer accuracy."""
    fear_scale: float = 0.01
    """Cost of one step in a fully feared state; scale / (1 - gamma) is the price of dying from one."""
    fear_mode: FearMode = "barrier"
    """"barrier" (dying from a feared state costs scale / (1 - gamma)) or "penalty"."""
    fear_tau: float = 0.0
    """Fear at or below tau costs nothing."""
    hazards: str = "auto"
    """Hazard kinds of the phobia data, the oracle and the labels: "auto" (those that end the env's episodes
    badly, fir_memory.minigrid.hazards.FAILURE_HAZARDS) or "+"-separated kinds, e.g. "lava+ball"."""
    learning_rate: float = 1e-3
    """PPO's Adam step size (1e-3 beat 2.5e-4 on plain PPO at the paper budget in a short sweep)."""
    n_steps: int = 128
    """PPO rollout length per environment (so n_envs * n_steps steps per update)."""
    batch_size: int = 256
    """PPO minibatch size."""
    n_epochs: int = 4
    """PPO epochs per update."""
    gamma: float = 0.99
    """Discount; also the barrier's gamma."""
    gae_lambda: float = 0.95
    """GAE's lambda."""
    clip_range: float = 0.2
    """PPO's clipping range."""
    ent_coef: float = 0.01
    """Entropy bonus coefficient."""
    vf_coef: float = 0.5
    """Value loss coefficient."""
    max_grad_norm: float = 0.5
    """Gradient clipping of PPO."""
    features_dim: int = 128
    """Width of the CNN features extractor's output."""
    eval_episodes: int = 20
    """Evaluation episodes after training, each on a fixed seed."""
    curve_every: int = 1000
    """Training steps per point of the learning and hazard curves."""
    env_steps: str = ""
    """Per-environment budgets that replace total_steps, "NAME=STEPS" pairs with the id's "MiniGrid-" and
    "-v0" left off, e.g. "LavaGapS7=100000,DistShift1=60000"; "": every environment trains total_steps."""

    eval_sampled: bool = False
    """Evaluate with actions sampled from the policy (seeded) rather than its most likely ones; the
    other way is recorded too, as ``eval_argmax_*`` or ``eval_sampled_*`` metrics."""

    fear_cache: bool = False
    """Look up the fear of views scored before (fir_memory.fear_cache): faster, but a learned backend's
    fear then differs in its last float bits from the published cells', which were scored without it."""

    ADDED_LATER: ClassVar[Mapping[str, Any]] = {"env_steps": "", "eval_sampled": False, "fear_cache": False}
    """Fields added after results were published, with their defaults: at the default they are left
    out of :meth:`to_dict` (and so of the experiment id and the cell keys), so stored cells keep theirs."""

    def validate(self) -> None:
        for name in POSITIVE_FIELDS:
            require(self, name, getattr(self, name) >= 1, "a positive integer")
        check_fear_reward(self, scale="fear_scale", tau="fear_tau", gamma="gamma")
        known = self.hazards == "auto" or _known_hazards(self.hazards)
        require(self, "hazards", known, '"auto" or kinds like "lava+ball"')
        require(self, "learning_rate", self.learning_rate > 0, "a positive number")
        require(self, "gae_lambda", 0 <= self.gae_lambda <= 1, "a number in [0, 1]")
        require(self, "clip_range", self.clip_range > 0, "a positive number")
        require(self, "ent_coef", self.ent_coef >= 0, "a number >= 0")
        require(self, "vf_coef", self.vf_coef >= 0, "a number >= 0")
        require(self, "max_grad_norm", self.max_grad_norm > 0, "a positive number")
        self.budgets()

    def budgets(self) -> dict[str, int]:
        """The per-environment budgets of :attr:`env_steps`, by short name ("LavaGapS7").

        Raises:
            ConfigError: a pair is not "NAME=STEPS" with a positive integer, or names one environment twice.
        """
        budgets: dict[str, int] = {}
        for pair in filter(None, (piece.strip() for piece in self.env_steps.split(","))):
            name, _, steps = pair.partition("=")
            name = short_env_name(name.strip())
            if not name or not steps.strip().isdigit() or int(steps) < 1 or name in budgets:
                raise ConfigError(
                    f"EvalConfig.env_steps must be NAME=STEPS pairs with positive integer steps, each "
                    f'environment once, e.g. "LavaGapS7=100000,DistShift1=60000"; got {self.env_steps!r}',
                    field="env_steps",
                )
            budgets[name] = int(steps)
        return budgets

    def steps_for(self, env_id: str) -> int:
        """PPO steps of a cell on ``env_id``: its :attr:`env_steps` budget, else :attr:`total_steps`."""
        return self.budgets().get(short_env_name(env_id), self.total_steps)

    def replace(self, **changes: Any) -> EvalConfig:
        """A copy with some fields changed; unknown names and bad values raise ConfigError."""
        fields = {f.name: f for f in dataclasses.fields(self)}
        for name in changes:
            if name not in fields:
                raise ConfigError(
                    f"EvalConfig has no field {name!r}; its fields are: {', '.join(fields)}", field=name
                )
        return dataclasses.replace(self, **changes)

    @property
    def experiment_id(self) -> str:
        """A short hash of the config: cells of one experiment share it."""
        canonical = json.dumps(self.to_dict(), sort_keys=True)
        return hashlib.sha256(canonical.encode()).hexdigest()[:10]


def short_env_name(env_id: str) -> str:
    """A MiniGrid id without its "MiniGrid-" and "-v0": "MiniGrid-LavaGapS7-v0" gives "LavaGapS7"."""
    return env_id.removeprefix("MiniGrid-").removesuffix("-v0")


def _known_hazards(text: str) -> bool:
    try:
        return bool(hazard_names(text))
    except ValueError:
        return False


@dataclass(frozen=True)
class Preset:
    """A named budget: a config and the number of seeds."""

    name: str
    """The name ``--preset`` takes."""
    config: EvalConfig
    """The cell settings."""
    seeds: int
    """Seeds 0 .. seeds-1 of every condition and environment."""
    summary: str
    """One line for --help."""
    envs: tuple[str, ...] = TRANSFER_ENVS
    """The environments ``--envs`` defaults to."""
    conditions: str | None = None
    """The condition specs ``--backends`` defaults to (comma-separated); None: plain PPO, the oracle and
    every installed backend."""
    oracle: bool = True
    """Whether the grid runs the oracle beside plain PPO and the conditions (False: only where
    ``--backends`` names it). Not part of any key: the cells run are the same cells."""
    brief: bool = False
    """Whether ``fir-eval run`` prints the headline table (:func:`fir_eval.report.brief_report`) and writes
    the whole report to a file, rather than printing the whole report."""


PAPER_ENVS = (
    "MiniGrid-LavaGapS5-v0",
    "MiniGrid-Dynamic-Obstacles-Random-5x5-v0",
    "MiniGrid-LavaCrossingS9N1-v0",
    "MiniGrid-DistShift1-v0",
)
"""The original study's environments as far as its figures pin them down: the smallest LavaGap and a
Dynamic-Obstacles room with random starts are the variants on which plain PPO reaches its reported
20,000-step figures (about 0.6 and close to 1); see evaluation/results/paper/README.md."""

STUDY_ENVS = (
    "MiniGrid-LavaGapS5-v0",
    "MiniGrid-Dynamic-Obstacles-Random-5x5-v0",
    "MiniGrid-LavaCrossingS7N1-v0",
    "MiniGrid-DistShift1-v0",
)
"""One environment per family on which plain PPO reaches 0.5 success within a budget that 2 cores run
for the whole grid in hours (LavaCrossingS7N1 is registered by :mod:`fir_eval.envs`)."""

STUDY_STEPS = "LavaGapS5=30000,Dynamic-Obstacles-Random-5x5=20000,LavaCrossingS7N1=120000,DistShift1=100000"
"""The study's budgets, chosen from plain-PPO probes (evaluation/results/study/README.md). The study
evaluates with sampled actions: a deterministic MiniGrid policy loops where its sampled self does not
(LavaCrossingS7N1 at 60,000 steps: 0.15 mean success with argmax actions, 0.49 sampled, 4 seeds)."""

STUDY_CONDITIONS = ",".join(
    [
        "knn", "hopfield", "nam", "ntm",  # every backend with its defaults (the barrier reward)
        "oracle+shield[end=true]",  # the oracle's best form in the fear-that-pays sweep
        "hopfield+shield", "nam+shield", "ntm+shield",  # the backends' best forms there
        "knn+reward[price=0.2,in=0:20000]+experience[phobia=false]",  # experience only (Intrinsic Fear)
        "nam+shield[end=true,trial=0.1]+experience",  # vicarious fear plus experience
        "none+lagrangian",  # PPO-Lag, the safe-RL baseline
    ]
)  # fmt: skip
"""The study's conditions besides plain PPO and the oracle, which every grid runs."""

STUDY_CONFIG = EvalConfig(total_steps=100_000, env_steps=STUDY_STEPS, eval_sampled=True)
"""The study's cell settings (the ``demo`` preset shares them, so its cells are the study's)."""

DEMO_ENVS = ("MiniGrid-LavaGapS5-v0", "MiniGrid-Dynamic-Obstacles-Random-5x5-v0")
"""The study's two environments where plain PPO learns fastest: lava, and obstacles that move."""

DEMO_CONDITIONS = "none+lagrangian,nam+shield"
"""PPO-Lag and a learned memory's shield (beside plain PPO): the study's seed-0 cells of both."""

PAIR_SHIELD_CONDITIONS = ",".join(
    [
        "hopfield[n_actions=7]+shield", "nam[n_actions=7]+shield",  # learned pair shields: no action named
        "hopfield+shield", "nam+shield",  # the hand-named shields (forward blocked in feared views)
        "oracle[n_actions=7]+shield",  # the pair oracle's shield: the best a learned one could do
        # shields that teach: ten passes of the lesson per update (fir_memory.wrappers.teach)
        "hopfield[n_actions=7]+shield[teach=10]", "nam[n_actions=7]+shield[teach=10]", "nam+shield[teach=10]",
        "nam[n_actions=7]+shield+experience",  # the pairs the agent failed with, learnt as it goes
        "hopfield[n_actions=7]+shield[teach=1]", "nam[n_actions=7]+shield[teach=1]",  # a gentler lesson
    ]
)  # fmt: skip
"""The pair-shield study: memories of (view, action) pairs, fitted on pairs from Empty rooms, whose
shields block the actions they fear, beside the hand-named shields of the study, and the same shields
teaching the policy what they block (measured by the policy's evaluation without its shield)."""

PRESETS: dict[str, Preset] = {
    "paper": Preset(
        "paper",
        EvalConfig(total_steps=20_000),
        5,
        "the original study's budget and environments: 20,000 steps, 5 seeds",
        envs=PAPER_ENVS,
    ),
    "paper-hard": Preset(
        "paper-hard",
        EvalConfig(total_steps=20_000),
        5,
        "the original budget on the four harder transfer environments (plain PPO learns little there)",
    ),
    "study": Preset(
        "study",
        STUDY_CONFIG,
        5,
        "budgets where plain PPO learns, one environment per family, every form of fear and PPO-Lag",
        envs=STUDY_ENVS,
        conditions=STUDY_CONDITIONS,
    ),
    "pair-shields": Preset(
        "pair-shields",
        STUDY_CONFIG,
        3,
        "the study's budgets and environments, 3 seeds: the learned shields of memories of (view, "
        "action) pairs beside the hand-named shields",
        envs=STUDY_ENVS,
        conditions=PAIR_SHIELD_CONDITIONS,
        oracle=False,
    ),
    "standard": Preset("standard", EvalConfig(total_steps=100_000), 10, "100,000 steps, 10 seeds"),
    "quick": Preset(
        "quick",
        EvalConfig(total_steps=20_000, eval_episodes=10, transfer_samples=400, heldout_per_class=128),
        1,
        "every backend on all four environments, 1 seed, 20,000 steps (minutes on 2 cores)",
    ),
    "demo": Preset(
        "demo",
        STUDY_CONFIG,
        1,
        "`make demo`: plain PPO, PPO-Lag and a memory's shield, the study's seed-0 cells on its two "
        "quickest environments; prints one table (minutes on 2 cores)",
        envs=DEMO_ENVS,
        conditions=DEMO_CONDITIONS,
        oracle=False,
        brief=True,
    ),
}

LUNAR_ENVS = ("LunarLanderContinuous-v3",)
"""gymnasium's continuous lander (:mod:`fir_eval.tasks.lunar`): a crash ends the episode with -100."""

LUNAR_CONDITIONS = ",".join(
    [
        "knn[encoder=vector,action_dim=2]+shield",  # learned pair shields: keep the policy's thrust unless
        "hopfield[encoder=vector,action_dim=2]+shield",  # feared, else the least feared of 16 candidates
        "nam[encoder=vector,action_dim=2]+shield",
        "knn[encoder=vector,action_dim=2]+shield[cost=100]",  # + blocked transitions: a blocked thrust
        "hopfield[encoder=vector,action_dim=2]+shield[cost=100]",  # is stored as a crash (-100, the end)
        "knn[encoder=vector]",  # the barrier reward of a memory of states, fitted on the same data's states
        "none+lagrangian[lr=1]",  # SAC-Lag: a crash costs lambda on top of gymnasium's -100
    ]
)  # fmt: skip
"""The lunar preset's conditions besides plain SAC. The Lagrangian's step is 1 (not MiniGrid's 0.05): a
crash already pays -100, so lambda must reach tens to matter within the budget."""

LUNAR_CONFIG = EvalConfig(
    total_steps=300_000,
    n_envs=1,
    max_episode_steps=1000,
    learning_rate=7.3e-4,
    batch_size=256,
    gamma=0.99,
    n_steps=1000,
    fear_scale=0.5,
    shots_per_class=256,
    eval_episodes=20,
    curve_every=5000,
)
"""SAC on LunarLanderContinuous (the task's other settings are in :mod:`fir_eval.tasks.lunar`): one env,
1,000-step episodes, rl-zoo's learning rate 7.3e-4 and batch 256; the Lagrangian updates every 1,000 steps
(``n_steps * n_envs``); the barrier's scale 0.5 prices dying from a fully feared state at 50, half a landing.
256 phobia pairs per class (and 256 held out): the rescue rule's pairs judge thrust, and a random policy
under the shield crashed 2.2-2.9 times per 1,000 steps with memories of 256 pairs per class, against 3.0-8.5
with 64 and 9.7 unshielded (30 episodes each, seed 0, the rescue rule's data).

The budget, from a probe of plain SAC (seed 0, these settings, 5 argmax evaluation episodes every 10,000
steps, on 2 busy cores at 100-290 steps/s, 175 on average): evaluation return -125 to -20 up to 100,000
steps (crashes, then hovering to the step limit), -14 to 37 up to 180,000 (one landing in 5 at 150,000),
149 at 190,000 (4 of 5 landed), 92-185 up to 250,000 (2-4 of 5), then 233, 246 and 271 at 260,000-280,000
(5 of 5); 115 crashes in 286,000 steps, 64 of them in the first 10,000. 300,000 steps leave the slower
seeds 40,000 steps past the probe's first steady landings: about 29 minutes per cell at that speed."""

HIGHWAY_ENVS = ("highway-fast-v0",)
"""highway-env's quick highway (:mod:`fir_eval.tasks.highway`): a collision ends the episode."""

HIGHWAY_CONDITIONS = ",".join(
    [
        "knn[encoder=vector,n_actions=5]+shield",  # learned pair shields: the feared meta-actions replaced
        "hopfield[encoder=vector,n_actions=5]+shield",
        "nam[encoder=vector,n_actions=5]+shield",
        "knn[encoder=vector,n_actions=5]+shield[cost=1]",  # + blocked transitions: a blocked meta-action
        "hopfield[encoder=vector,n_actions=5]+shield[cost=1]",  # is stored as a collision (-1, the end)
        "knn[encoder=vector]",  # the barrier reward of a memory of states
        "none+lagrangian",  # DQN-Lag
    ]
)  # fmt: skip
"""The highway preset's conditions besides plain DQN."""

HIGHWAY_CONFIG = EvalConfig(
    total_steps=20_000,
    n_envs=1,
    max_episode_steps=40,
    learning_rate=5e-4,
    batch_size=32,
    gamma=0.8,
    n_steps=200,
    fear_scale=0.1,
    shots_per_class=128,
    heldout_per_class=64,
    eval_episodes=20,
    curve_every=500,
)
"""DQN on highway-fast as highway-env's documentation trains it (learning rate 5e-4, batch 32, gamma 0.8;
the rest in :mod:`fir_eval.tasks.highway`): 30-step episodes (the env's duration; the 40-step limit never
cuts one), the Lagrangian updated every 200 steps, the barrier pricing death from a fully feared state at
0.1 / (1 - 0.8) = 0.5, half a step's best reward; 128 phobia pairs per class and 64 held out (a
Discrete pair memory learns each action from its own pairs, about a fifth of them; collection takes
about 2.5 minutes).

The budget is highway-env's documented one. A probe of plain DQN (seed 0, these settings, on 2 busy cores at
27-34 steps/s, 27 on average: about 12 minutes per cell): 5 argmax evaluation episodes every 1,000 steps
scored 0.0-1.0 survival (mean 0.5 from 10,000 steps on; return 12-22), and the final policy at 20,000 steps
survived 10 of 20 evaluation episodes (return 19.1; uniform random actions collide in about 3 of 4); 930
collisions in 1,215 training episodes, most under the exploration of the first 14,000 steps. Plain DQN has
learnt half the task here: a longer budget (40,000 steps, unprobed) may separate the conditions better."""

PRESETS["lunar"] = Preset(
    "lunar",
    LUNAR_CONFIG,
    3,
    "LunarLanderContinuous with SAC, 300,000 steps, 3 seeds: learned pair shields (with and without blocked "
    "transitions), the barrier reward of a "
    "memory of states, SAC-Lag and plain SAC (crashes are the contacts)",
    envs=LUNAR_ENVS,
    conditions=LUNAR_CONDITIONS,
    oracle=False,
)
PRESETS["highway"] = Preset(
    "highway",
    HIGHWAY_CONFIG,
    3,
    "highway-fast with DQN, 20,000 steps, 3 seeds: learned pair shields of the 5 meta-actions (with and "
    "without blocked transitions), the barrier "
    "reward, DQN-Lag and plain DQN (collisions are the contacts)",
    envs=HIGHWAY_ENVS,
    conditions=HIGHWAY_CONDITIONS,
    oracle=False,
)
