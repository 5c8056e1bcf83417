"""Deprecated old path: its names moved (kept for one release; each import warns with the new path)."""

from fir_memory._moved import moved_names

__getattr__ = moved_names(
    __name__,
    {
        "FearShaping": "fir_memory.forms.shaping:FearShaping",
        "FearMode": "fir_memory.forms.shaping:FearMode",
        "DeathPriceWarning": "fir_memory.forms.shaping:DeathPriceWarning",
        "check_fear_reward": "fir_memory.forms.shaping:check_fear_reward",
    },
)
