"""Neural attention memory (Nam & Seo 2023) fear memory for fir-memory, registered as backend ``nam``."""

from fir_memory_nam.memory import NAMConfig, NAMMemory

__all__ = ["NAMConfig", "NAMMemory"]
