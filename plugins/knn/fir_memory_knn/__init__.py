"""kNN baseline fear memory for fir-memory, registered as backend ``knn``."""

from fir_memory_knn.memory import KNNConfig, KNNMemory

__all__ = ["KNNConfig", "KNNMemory"]
