"""Deprecated old path: its names moved (kept for one release; each import warns with the new path)."""

from fir_memory._moved import moved_names

__getattr__ = moved_names(
    __name__,
    {
        "FearSignal": "fir_memory.wrappers.env:FearSignal",
        "observation_image": "fir_memory.wrappers.common:observation_image",
        "check_fitted": "fir_memory.wrappers.common:check_fitted",
        "find_signal": "fir_memory.wrappers.common:find_signal",
        "signal_below": "fir_memory.wrappers.common:signal_below",
    },
)
