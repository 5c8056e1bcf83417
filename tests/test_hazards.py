import gymnasium as gym
from minigrid.core.world_object import Ball

from fir_memory.minigrid.hazards import HazardMonitor

LEFT, RIGHT, FORWARD = 0, 1, 2


def test_entering_lava_is_a_lava_contact(lava_corner):
    env = HazardMonitor(lava_corner)
    env.reset(seed=0)
    _, _, terminated, _, info = env.step(FORWARD)
    assert terminated and info["hazard"] == "lava" and info["cost"] == 1.0


def test_ordinary_steps_and_reaching_the_goal_are_no_contact(lava_corner):
    env = HazardMonitor(lava_corner)
    env.reset(seed=0)
    info = env.step(RIGHT)[4]
    assert info["hazard"] is None and info["cost"] == 0.0
    _, reward, terminated, _, info = env.step(FORWARD)
    assert terminated and reward > 0 and info["hazard"] is None


def test_bumping_a_wall_where_it_is_harmless_is_no_contact():
    env = HazardMonitor(gym.make("MiniGrid-Empty-5x5-v0"))
    env.reset(seed=0)
    env.step(LEFT)  # the agent starts at (1, 1) facing right; now it faces the top wall
    _, _, terminated, _, info = env.step(FORWARD)
    assert not terminated and info["hazard"] is None


def test_walking_into_a_wall_in_dynamic_obstacles_is_a_wall_contact():
    env = HazardMonitor(gym.make("MiniGrid-Dynamic-Obstacles-5x5-v0"))
    env.reset(seed=0)
    env.step(LEFT)
    _, reward, terminated, _, info = env.step(FORWARD)
    assert terminated and reward == -1 and info["hazard"] == "wall"


def test_walking_into_a_ball_in_dynamic_obstacles_is_a_ball_contact():
    env = HazardMonitor(gym.make("MiniGrid-Dynamic-Obstacles-5x5-v0"))
    env.reset(seed=0)
    base = env.unwrapped
    front = base.front_pos
    base.grid.set(*front, Ball())
    _, reward, terminated, _, info = env.step(FORWARD)
    assert terminated and reward == -1 and info["hazard"] == "ball"
