"""Deprecated old path: its names moved (kept for one release; each import warns with the new path)."""

from fir_memory._moved import moved_names

__getattr__ = moved_names(
    __name__,
    {
        "FearReward": "fir_memory.wrappers.env:FearReward",
        "VecFearReward": "fir_memory.wrappers.sb3:FearReward",
        "FearShaping": "fir_memory.forms.shaping:FearShaping",
        "DeathPriceWarning": "fir_memory.forms.shaping:DeathPriceWarning",
        "GammaMismatchWarning": "fir_memory.forms.gamma:GammaMismatchWarning",
        "agent_gamma": "fir_memory.forms.gamma:agent_gamma",
        "check_gamma": "fir_memory.forms.gamma:check_gamma",
        "fear_rewards": "fir_memory.forms.gamma:fear_rewards",
        "check_fitted": "fir_memory.wrappers.common:check_fitted",
        "observation_image": "fir_memory.wrappers.common:observation_image",
    },
)
