"""Fear on gymnasium's vector API: the batched wrappers against per-env wrappers, both autoreset modes."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AsyncVectorEnv, SyncVectorEnv
from minigrid.wrappers import ImgObsWrapper

import fir_memory
from fir_memory import ConfigError, FirMemoryError
from fir_memory.forms import FearSchedule, ShieldCost, ShieldRule
from fir_memory.wrappers.env import FearReward, FearShield, FearSignal
from fir_memory.wrappers.vector import FearReward as GymVecFearReward
from fir_memory.wrappers.vector import FearShield as GymVecFearShield
from fir_memory.wrappers.vector import FearSignal as GymVecFearSignal
from fir_memory.wrappers.vector import autoreset_mode

from .conftest import LavaCorner

MODES = ["NextStep", "SameStep"]
N = 4
REWARD = {"scale": 0.1, "death_price": 0.5, "tau": 0.2}


def lava_gap(max_steps: int = 12) -> gym.Env:
    return ImgObsWrapper(gym.make("MiniGrid-LavaGapS5-v0", max_steps=max_steps))


def lava_gap_dict() -> gym.Env:
    return gym.make("MiniGrid-LavaGapS5-v0", max_steps=12)


def cartpole() -> gym.Env:
    return gym.make("CartPole-v1")


class CountingMemory:
    """Counts a memory's fear calls and the batch sizes, passing them on."""

    def __init__(self, memory):
        self.memory, self.calls = memory, []
        original = memory.fear

        def fear(obs, **kwargs):
            self.calls.append(len(obs))
            return original(obs, **kwargs)

        memory.fear = fear


@pytest.fixture
def oracle():
    return fir_memory.create("oracle")


@pytest.fixture(scope="module")
def cartpole_knn():
    from fir_memory.cartpole import danger_pair

    train, heldout = danger_pair(32, 32, seed=0)
    memory = fir_memory.create("knn", encoder="vector")
    memory.fit(train, heldout=heldout)
    return memory


def run_pair(per_env, batched, steps: int, actions: int, seed: int = 0):
    """Step both vector envs with the same actions; yield their step results side by side."""
    first_a, info_a = per_env.reset(seed=seed)
    first_b, info_b = batched.reset(seed=seed)
    np.testing.assert_array_equal(first_a, first_b)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        action = rng.integers(0, actions, per_env.num_envs)
        yield per_env.step(action), batched.step(action)


def ended_count(result) -> int:
    return int((result[2] | result[3]).sum())


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("schedule", [None, FearSchedule(phase_in=(0, 200))], ids=["constant", "scheduled"])
def test_the_batched_reward_equals_per_env_fear_rewards_on_the_same_transitions(oracle, mode, schedule):
    kwargs = dict(REWARD, **({} if schedule is None else {"schedule": schedule}))
    per_env = SyncVectorEnv([lambda: FearReward(lava_gap(), oracle, **kwargs)] * N, autoreset_mode=mode)
    batched = GymVecFearReward(SyncVectorEnv([lava_gap] * N, autoreset_mode=mode), oracle, **kwargs)
    endings = terminations = feared = 0
    for a, b in run_pair(per_env, batched, 300, 3):
        np.testing.assert_array_equal(a[0], b[0])
        if schedule is None:
            np.testing.assert_array_equal(a[1], b[1])
        endings += ended_count(b)
        terminations += int(b[2].sum())
        feared += int((b[4]["fear_reward"] != 0).sum())
    if schedule is not None:  # the schedule counts env steps: per env, or num_envs per vector step
        assert batched.steps == 300 * N
    assert endings > 20 and terminations > 5 and feared > 50  # lava, time limits and fear all happened


def test_the_batched_reward_equals_per_env_fear_rewards_with_a_dense_memory(cartpole_knn):
    per_env = SyncVectorEnv([lambda: FearReward(cartpole(), cartpole_knn, scale=0.05)] * N)
    batched = GymVecFearReward(SyncVectorEnv([cartpole] * N), cartpole_knn, scale=0.05)
    endings = 0
    for a, b in run_pair(per_env, batched, 200, 2):
        # A batch is scored in one product, a row alone in another: float32 rounding may differ.
        np.testing.assert_allclose(a[1], b[1], rtol=0, atol=1e-5)
        endings += ended_count(b)
    assert endings > 10


@pytest.mark.parametrize("mode", MODES)
def test_one_memory_call_per_vector_step_even_when_episodes_end(oracle, mode):
    counter = CountingMemory(oracle)
    envs = GymVecFearReward(SyncVectorEnv([lava_gap] * N, autoreset_mode=mode), oracle, **REWARD)
    envs.reset(seed=0)
    counter.calls.clear()
    rng = np.random.default_rng(0)
    endings = 0
    for _ in range(100):
        endings += ended_count(envs.step(rng.integers(0, 3, N)))
    assert len(counter.calls) == 100 and endings > 5
    if mode == "SameStep":  # the final observations join the batch
        assert sum(counter.calls) == 100 * N + endings
    else:
        assert set(counter.calls) == {N}


def test_next_step_reset_steps_carry_no_fear_reward_and_mask_fear_before(oracle):
    envs = GymVecFearReward(SyncVectorEnv([lambda: LavaCorner()] * 2), oracle, scale=0.01, gamma=0.99)
    _, info = envs.reset(seed=0)
    np.testing.assert_array_equal(info["fear"], [1.0, 1.0])  # both face the lava
    _, reward, terminated, _, info = envs.step(np.array([2, 1]))  # env 0 walks into it
    assert terminated.tolist() == [True, False]
    assert reward[0] == pytest.approx(-0.01 / (1 - 0.99))  # the barrier's price, from the true s
    assert info["_fear_before"].all()
    obs, reward, terminated, truncated, info = envs.step(np.array([1, 1]))  # env 0 is reset
    assert envs.signal.resetting.tolist() == [True, False]
    assert reward[0] == 0.0 and info["fear_reward"][0] == 0.0 and not terminated[0]
    assert info["_fear_before"].tolist() == [False, True]
    assert info["fear"][0] == 1.0 == envs.signal.fear[0]  # the new episode starts facing the lava
    for key in ("fear", "fear_before", "extrinsic_reward", "fear_reward", "intrinsic_reward"):
        assert info[key].shape == (2,) and info["_" + key].dtype == bool


def test_same_step_prices_the_ending_from_its_final_observation(oracle):
    envs = GymVecFearReward(
        SyncVectorEnv([lambda: LavaCorner(max_steps=3)] * 2, autoreset_mode="SameStep"), oracle, scale=0.01
    )
    envs.reset(seed=0)
    envs.step(np.array([1, 0]))  # env 0 turns to face the goal, env 1 turns left
    envs.step(np.array([0, 1]))
    _, reward, terminated, truncated, info = envs.step(np.array([1, 0]))  # the time limit: both truncated
    assert truncated.all() and not terminated.any()
    np.testing.assert_array_equal(info["fear"], [envs.signal.fear_after[0], envs.signal.fear_after[1]])
    final = np.stack([o["image"] for o in info["final_obs"]])  # dict observations
    np.testing.assert_array_equal(info["fear"], oracle.fear(final))  # s' is the final view
    np.testing.assert_array_equal(envs.signal.fear, oracle.fear(envs.signal.observations))  # s: the reset


def test_dict_observations_and_make_vec_with_wrappers(oracle):
    envs = gym.make_vec(
        "MiniGrid-LavaGapS5-v0", num_envs=2, vectorization_mode="sync", wrappers=[ImgObsWrapper]
    )
    envs = GymVecFearReward(envs, oracle, scale=0.01)
    envs.reset(seed=0)
    assert envs.step(np.array([2, 2]))[4]["fear"].shape == (2,)
    dict_envs = GymVecFearReward(SyncVectorEnv([lava_gap_dict] * 2), oracle, scale=0.01)
    obs, _ = dict_envs.reset(seed=0)
    assert isinstance(obs, dict) and dict_envs.signal.fear.shape == (2,)


def test_async_vector_env_gives_the_same_rewards(oracle):
    per_env = SyncVectorEnv([lambda: FearReward(lava_gap(), oracle, **REWARD)] * 2)
    batched = GymVecFearReward(AsyncVectorEnv([lava_gap] * 2), oracle, **REWARD)
    try:
        for a, b in run_pair(per_env, batched, 60, 3):
            np.testing.assert_array_equal(a[1], b[1])
    finally:
        batched.close()


def test_disabled_autoreset_rescores_what_reset_mask_resets(oracle):
    envs = GymVecFearSignal(SyncVectorEnv([lambda: LavaCorner()] * 2, autoreset_mode="Disabled"), oracle)
    assert autoreset_mode(envs) == "Disabled"
    envs.reset(seed=0)
    envs.step(np.array([1, 1]))
    assert envs.fear.tolist() == [0.0, 0.0]
    envs.reset(options={"reset_mask": np.array([True, False])})
    assert envs.fear.tolist() == [1.0, 0.0]


def test_stacked_forms_share_one_signal_and_the_shield_matches_the_per_env_shield(oracle):
    counter = CountingMemory(oracle)
    rule, cost = ShieldRule(threshold=0.5), ShieldCost(cost=0.05, trial=0.0)

    def single():
        return FearReward(FearShield(FearSignal(lava_gap(), oracle), rule=rule, cost=cost), **REWARD)

    per_env = SyncVectorEnv([single] * N)
    batched = GymVecFearSignal(SyncVectorEnv([lava_gap] * N), oracle)
    batched = GymVecFearReward(GymVecFearShield(batched, rule=rule, cost=cost), **REWARD)
    shielded = 0
    for a, b in run_pair(per_env, batched, 200, 3):
        np.testing.assert_array_equal(a[1], b[1])
        np.testing.assert_array_equal(a[0], b[0])
        shielded += int(b[4]["shielded"].sum())
        np.testing.assert_allclose(b[4]["intrinsic_reward"], b[4]["fear_reward"] + b[4]["shield_cost"])
    assert shielded > 10
    per_call = [size for size in counter.calls if size == N]
    assert len(per_call) >= 200  # the batched side: one call per vector step for both forms


def test_the_shield_answers_action_masks_and_refuses_the_emergency_stop(oracle):
    envs = GymVecFearShield(SyncVectorEnv([lambda: LavaCorner()] * 2), oracle)
    envs.reset(seed=0)
    masks = envs.action_masks()
    assert masks.shape == (2, 7) and not masks[:, 2].any() and masks[:, 0].all()
    with pytest.raises(ConfigError, match="emergency stop"):
        GymVecFearShield(SyncVectorEnv([lava_gap]), oracle, cost=ShieldCost(end=True))
    with pytest.raises(FirMemoryError, match="already has a FearSignal"):
        GymVecFearReward(GymVecFearSignal(SyncVectorEnv([lava_gap]), oracle), oracle, scale=0.01)
    with pytest.raises(FirMemoryError, match="needs a memory"):
        GymVecFearReward(SyncVectorEnv([lava_gap]), scale=0.01)
