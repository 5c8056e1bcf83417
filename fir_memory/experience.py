"""Deprecated old path: its names moved (kept for one release; each import warns with the new path)."""

from fir_memory._moved import moved_names

__getattr__ = moved_names(
    __name__,
    {
        "ExperienceRecorder": "fir_memory.forms.experience:ExperienceRecorder",
        "ExperienceSettings": "fir_memory.forms.experience:ExperienceSettings",
        "FailurePredicate": "fir_memory.forms.experience:FailurePredicate",
        "default_failure": "fir_memory.forms.experience:default_failure",
        "FearExperience": "fir_memory.wrappers.env:FearExperience",
    },
)
