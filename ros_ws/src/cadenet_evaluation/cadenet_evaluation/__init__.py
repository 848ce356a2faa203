"""Offline evaluation and benchmarks of CADENet."""
