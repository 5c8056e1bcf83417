"""Environment ids checked before any work: a command refuses one that is not a registered MiniGrid id."""

from __future__ import annotations

from fir_memory.errors import DataError


def minigrid_env(env_id: str, option: str = "environment") -> str:
    """Check that ``env_id`` names a registered MiniGrid environment, before any work is done.

    Args:
        env_id: the id given.
        option: how the command line calls it, for the message.

    Returns:
        The id.

    Raises:
        DataError: it is not registered with gymnasium, or is not a MiniGrid environment.
    """
    import gymnasium as gym
    import minigrid  # noqa: F401  (registers the MiniGrid environments)

    expected = "expected a MiniGrid environment id such as MiniGrid-LavaGapS7-v0"
    if not isinstance(env_id, str) or not env_id.strip():
        raise DataError(f"{option} is empty; {expected}")
    try:
        spec = gym.spec(env_id)
    except gym.error.Error as error:
        raise DataError(
            f"{option} {env_id!r} is not a registered environment ({error}); {expected}"
        ) from None
    entry = spec.entry_point
    module = entry if isinstance(entry, str) else getattr(entry, "__module__", "")
    if not str(module).startswith("minigrid"):
        raise DataError(f"{option} {env_id!r} is not a MiniGrid environment (it is {module}); {expected}")
    return env_id
