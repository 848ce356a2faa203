"""Shared code of every CADENet package."""
