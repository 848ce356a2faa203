"""The offline DAWN evaluation of the quality stream (C1 vs C2, routing modes, fusion, tuning)."""
