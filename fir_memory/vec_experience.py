"""Deprecated old path: its names moved (kept for one release; each import warns with the new path)."""

from fir_memory._moved import moved_names

__getattr__ = moved_names(
    __name__,
    {
        "VecFearExperience": "fir_memory.wrappers.sb3:FearExperience",
    },
)
