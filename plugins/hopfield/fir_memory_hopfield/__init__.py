"""Modern Hopfield fear memory for fir-memory."""

from fir_memory_hopfield.retrieval import retrieve

__all__ = ["retrieve"]
