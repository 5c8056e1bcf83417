"""Modern Hopfield fear memory for fir-memory, registered as backend ``hopfield``."""

from fir_memory_hopfield.memory import HopfieldConfig, HopfieldMemory
from fir_memory_hopfield.retrieval import retrieve

__all__ = ["HopfieldConfig", "HopfieldMemory", "retrieve"]
