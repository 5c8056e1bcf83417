"""NTM-style memory-augmented network fear memory for fir-memory, registered as backend ``ntm``."""
