"""
pytest at the repository root.

The system tests' helpers (tests/cadenet_testing.py) are importable from every test, the package tests included; they
are test code, not installed.
"""
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent / "tests"))
