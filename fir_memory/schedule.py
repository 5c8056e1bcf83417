"""Deprecated old path: its names moved (kept for one release; each import warns with the new path)."""

from fir_memory._moved import moved_names

__getattr__ = moved_names(
    __name__,
    {
        "FearSchedule": "fir_memory.forms.schedule:FearSchedule",
        "CONSTANT": "fir_memory.forms.schedule:CONSTANT",
    },
)
