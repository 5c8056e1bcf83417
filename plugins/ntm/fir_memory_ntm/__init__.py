"""NTM-style memory-augmented network fear memory for fir-memory, registered as backend ``ntm``."""

from fir_memory_ntm.memory import MemoryState, NTMConfig, NTMMemory

__all__ = ["MemoryState", "NTMConfig", "NTMMemory"]
