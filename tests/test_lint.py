"""Lint as ros2/demos does: ament_flake8 (with the project's pinned configuration) and ament_pep257, clean."""
import pathlib
import shutil
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PATHS = [str(p) for p in sorted((ROOT / "ros_ws" / "src").iterdir()) if (p / "package.xml").is_file()] + \
    [str(ROOT / "tests"), str(ROOT / "tools"), str(ROOT / "conftest.py")]
CONFIG = ROOT / "tools" / "lint" / "ament_flake8.ini"


def run(tool: str, *args: str) -> subprocess.CompletedProcess:
    executable = shutil.which(tool)
    if executable is None:
        pytest.skip(f"{tool} is not installed (make setup installs it from requirements.txt)")
    return subprocess.run([executable, *args], capture_output=True, text=True, cwd=ROOT)


def test_ament_flake8():
    result = run("ament_flake8", "--config", str(CONFIG), *PATHS)
    assert result.returncode == 0, result.stdout[-8000:] + result.stderr[-2000:]


def test_ament_pep257():
    result = run("ament_pep257", *PATHS)
    assert result.returncode == 0, result.stdout[-8000:] + result.stderr[-2000:]
