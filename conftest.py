"""
pytest at the repository root.

The system tests' helpers (tests/cadenet_testing.py) are importable from every test, the package tests included; they
are test code, not installed.
"""
import os
import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent / "tests"))


@pytest.fixture(scope="session", autouse=True)
def background_load():
    """
    With CADENET_TEST_LOAD_NICE=N (``make test-under-load``: 19), run the whole suite beside one busy process per core.

    The suite must hold on a busy machine (CI's on a busy day, a car's computer): a test that fails only under
    load finds either a real fault under load or a test that measures the machine instead of the code.
    """
    nice = os.environ.get("CADENET_TEST_LOAD_NICE", "")
    if not nice:
        yield None
        return
    from cadenet_evaluation.load import busy_load

    with busy_load(nice=int(nice)) as processes:
        print(f"\n[conftest] running beside {len(processes)} busy processes at nice {nice}")
        yield processes
