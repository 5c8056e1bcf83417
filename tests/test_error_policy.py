"""One error policy: what the library raises on bad input is a FirMemoryError, and the built-in type too.

Callers can catch ``FirMemoryError`` for everything, or the built-in exception they
caught before (``ValueError``, ``TypeError``, ``RuntimeError``, ...), which each
error still derives from.
"""

from __future__ import annotations

import ast
import builtins
import inspect
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import fir_memory
from fir_memory import errors, metrics
from fir_memory.forms.gamma import agent_gamma
from fir_memory.growable import Growable
from fir_memory.minigrid.codes import hazard_names
from fir_memory.wrappers.common import check_fitted
from fir_memory.wrappers.env import FearSignal

CORE = Path(fir_memory.__file__).parent

ALLOWED_BUILTIN_RAISES = {
    ("checkpoint.py", "ValueError"),  # in the JSON parser's hook, caught and made a CheckpointError
    ("_moved.py", "AttributeError"),  # the protocol of a module __getattr__
    ("grammar.py", "ValueError"),  # inside parse_window's own try, caught and made a ConfigError
    ("sb3.py", "ImportError"),  # stable-baselines3 missing: the ordinary signal of a missing extra
    ("contract.py", "ImportError"),  # pytest missing for parametrize_backend_checks: the same signal
    ("teach.py", "ImportError"),  # stable-baselines3 missing for the shield's teacher: the same signal
    ("capacity.py", "AssertionError"),  # fir_memory.testing.capacity: a failed check, as a test reports it
    ("registry.py", "KeyboardInterrupt"),  # a Ctrl-C of the user while a plugin imports, passed on
}


def test_every_error_class_is_a_fir_memory_error():
    members = inspect.getmembers(errors, inspect.isclass)
    classes = [cls for _, cls in members if issubclass(cls, Exception) and not issubclass(cls, Warning)]
    assert len(classes) > 10
    assert all(issubclass(cls, errors.FirMemoryError) for cls in classes)
    warned = [cls for _, cls in members if issubclass(cls, Warning)]
    assert warned == [errors.FitWarning] and issubclass(errors.FitWarning, UserWarning)
    assert all(name in fir_memory.__all__ for name, cls in inspect.getmembers(errors, inspect.isclass))


def test_the_core_raises_builtin_exceptions_only_where_listed():
    found = set()
    for path in sorted(CORE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Raise) and node.exc is not None:
                exc = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
                if isinstance(exc, ast.Name) and isinstance(getattr(builtins, exc.id, None), type):
                    found.add((path.name, exc.id))
    assert found <= ALLOWED_BUILTIN_RAISES, sorted(found - ALLOWED_BUILTIN_RAISES)


VIEW = np.zeros((7, 7, 3), np.uint8)
BAD_INPUT = {
    "backend-name": (lambda: fir_memory.register_backend("A", dict), errors.InvalidArgumentError, ValueError),
    "backend-class": (lambda: fir_memory.register_backend("ok", dict), errors.ArgumentTypeError, TypeError),
    "metrics": (lambda: metrics.accuracy(np.zeros(3), np.zeros(2)), errors.DataError, ValueError),
    "hazards": (lambda: hazard_names("lava+fire"), errors.ConfigError, ValueError),
    "memory": (lambda: check_fitted("a memory"), errors.ArgumentTypeError, TypeError),
    "gamma": (lambda: agent_gamma("gamma"), errors.ArgumentTypeError, TypeError),
    "growable": (lambda: Growable(torch.zeros(2, 3)).append(torch.ones(2, 4)), errors.InvalidArgumentError,
                 ValueError),
    "append": (lambda: fir_memory.create("oracle").append(VIEW, 1), errors.NotSupportedError,
               NotImplementedError),
}  # fmt: skip


@pytest.mark.parametrize(("call", "kind", "builtin"), BAD_INPUT.values(), ids=BAD_INPUT.keys())
def test_bad_input_raises_a_library_error_that_is_also_the_builtin_one(call, kind, builtin):
    with pytest.raises(kind) as caught:
        call()
    assert isinstance(caught.value, errors.FirMemoryError) and isinstance(caught.value, builtin)


def test_a_config_error_keeps_its_field_through_create_and_hazards():
    with pytest.raises(errors.ConfigError) as caught:
        hazard_names("fire")
    assert caught.value.field == "hazards"
    with pytest.raises(errors.ConfigError) as caught:
        fir_memory.create("knn", k=0)
    assert caught.value.field == "k"


def test_loading_a_checkpoint_as_another_class_is_a_checkpoint_type_error(tmp_path, phobia_pair):
    memory = fir_memory.create("knn")
    memory.fit(*phobia_pair[:1])
    memory.save(tmp_path / "knn.safetensors")
    oracle_class = type(fir_memory.create("oracle"))
    with pytest.raises(errors.CheckpointTypeError, match="not a OracleMemory") as caught:
        oracle_class.load(tmp_path / "knn.safetensors")
    assert isinstance(caught.value, TypeError) and isinstance(caught.value, errors.CheckpointError)


def test_stepping_before_reset_is_a_not_reset_error(constant_memory):
    env = FearSignal(gym.make("MiniGrid-Empty-5x5-v0"), constant_memory(0.5))
    with pytest.raises(errors.NotResetError) as caught:
        env.step(0)
    assert isinstance(caught.value, RuntimeError)


def test_the_vector_signal_refuses_a_step_before_reset_and_an_env_without_terminal_views(constant_memory):
    from minigrid.wrappers import ImgObsWrapper
    from stable_baselines3.common.vec_env import DummyVecEnv, VecEnvWrapper

    from fir_memory.wrappers.sb3 import FearSignal as VecFearSignal

    venv = DummyVecEnv([lambda: ImgObsWrapper(gym.make("MiniGrid-Empty-5x5-v0", max_steps=2))])
    signal = VecFearSignal(venv, constant_memory(0.5))
    with pytest.raises(errors.NotResetError) as caught:
        signal.step(np.zeros(1, dtype=np.int64))
    assert isinstance(caught.value, RuntimeError)

    class DropTerminal(VecEnvWrapper):
        def reset(self):
            return self.venv.reset()

        def step_wait(self):
            obs, rewards, dones, infos = self.venv.step_wait()
            for info in infos:
                info.pop("terminal_observation", None)
            return obs, rewards, dones, infos

    signal = VecFearSignal(DropTerminal(venv), constant_memory(0.5))
    signal.reset()
    with pytest.raises(errors.MissingInfoError, match="terminal_observation") as caught:
        for _ in range(3):  # the 2-step limit ends the episode
            signal.step(np.zeros(1, dtype=np.int64))
    assert isinstance(caught.value, KeyError)


def test_a_backend_that_scores_the_wrong_shape_raises_a_backend_error(constant_memory):
    memory = constant_memory(0.5)
    memory.score = lambda features: torch.zeros(len(features) + 1)
    with pytest.raises(errors.BackendError, match="returned shape") as caught:
        memory.fear(np.zeros((3, 7, 7, 3), np.uint8))
    assert isinstance(caught.value, RuntimeError)


@pytest.mark.parametrize("where", [0, 2, 4095])
def test_a_backend_that_scores_nan_raises_a_backend_error(constant_memory, where):
    memory = constant_memory(0.5)
    memory.fear_cache.capacity = 0

    def score(features):
        values = torch.full((len(features),), 0.5)
        values[where % len(features)] = math.nan
        return values

    memory.score = score
    with pytest.raises(errors.BackendError, match="NaN fear"):
        memory.fear(np.zeros((3 if where < 3 else 4096, 7, 7, 3), np.uint8))


def test_infinite_and_out_of_range_scores_are_clipped_not_taken_for_nan(constant_memory):
    memory = constant_memory(0.5)
    memory.fear_cache.capacity = 0
    memory.score = lambda features: torch.tensor([math.inf, -math.inf, 2.0, -1.0, 0.25, 3e38])
    np.testing.assert_array_equal(
        memory.fear(np.zeros((6, 7, 7, 3), np.uint8)), np.array([1, 0, 1, 0, 0.25, 1], np.float32)
    )


def test_the_harness_store_errors_are_library_errors_too(tmp_path):
    store = pytest.importorskip("fir_eval.store")
    path = tmp_path / "not-a-store.sqlite"
    path.write_bytes(b"this is not SQLite" * 100)
    with pytest.raises(errors.FirMemoryError) as caught:
        store.ResultStore(path)
    assert isinstance(caught.value, store.StoreError) and isinstance(caught.value, RuntimeError)
