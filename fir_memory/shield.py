"""Deprecated old path: its names moved (kept for one release; each import warns with the new path)."""

from fir_memory._moved import moved_names

__getattr__ = moved_names(
    __name__,
    {
        "ShieldRule": "fir_memory.forms.shield:ShieldRule",
        "ShieldCost": "fir_memory.forms.shield:ShieldCost",
        "MINIGRID_FORWARD": "fir_memory.forms.shield:MINIGRID_FORWARD",
        "MINIGRID_DONE": "fir_memory.forms.shield:MINIGRID_DONE",
        "FearShield": "fir_memory.wrappers.env:FearShield",
    },
)
