"""Deprecated old path: its names moved (kept for one release; each import warns with the new path)."""

from fir_memory._moved import moved_names

__getattr__ = moved_names(
    __name__,
    {
        "GymVecFearSignal": "fir_memory.wrappers.vector:FearSignal",
        "GymVecFearReward": "fir_memory.wrappers.vector:FearReward",
        "GymVecFearShield": "fir_memory.wrappers.vector:FearShield",
        "autoreset_mode": "fir_memory.wrappers.vector:autoreset_mode",
    },
)
