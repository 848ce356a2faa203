"""
A node that cannot do its job as configured says why and exits with status 2, rather than running idle.

Every parameter is checked at start against the model and the other parameters; cadenet_launch
does not restart a node that exits 2 (it would fail the same way).
"""
import subprocess

import pytest

from cadenet_bringup.graph_spec import find_executable
from cadenet_testing import offline_model_dir

pytestmark = pytest.mark.system
MODEL = offline_model_dir()


def start(package: str, executable: str, env: dict, *overrides: str) -> subprocess.CompletedProcess:
    command = [str(find_executable(package, executable)), "--ros-args"]
    for override in overrides:
        command += ["-p", override]
    return subprocess.run(command, env=env, capture_output=True, text=True, timeout=120)


@pytest.mark.skipif(not MODEL.is_dir(), reason=f"offline YOLO11n not found at {MODEL}")
def test_class_ids_the_model_does_not_have(ros_env):
    result = start("cadenet_safety", "safety_node", ros_env, "classes:=[999]", "warm_up:=false")
    assert result.returncode == 2, result.stdout + result.stderr
    assert "class ids 0 to 79 only" in result.stdout + result.stderr


def test_inconsistent_thresholds(ros_env):
    result = start("cadenet_quality", "quality_node", ros_env, "canny_low:=300.0")
    assert result.returncode == 2, result.stdout + result.stderr
    assert "canny_low 300.0 must not exceed canny_high 200.0" in result.stdout + result.stderr


def test_a_quality_node_without_weights_and_no_fallback(ros_env, tmp_path):
    env = dict(ros_env, CADENET_MODEL_DIR=str(tmp_path))
    result = start("cadenet_quality", "quality_node", env, "quality_model:=/nonexistent/model.onnx",
                   "quality_model_fallback:=''", "allow_download:=false")
    assert result.returncode == 2, result.stdout + result.stderr
    assert "no quality detector" in result.stdout + result.stderr


def test_an_out_of_range_value_names_the_parameter(ros_env):
    result = start("cadenet_tracker", "tracker_node", ros_env, "iou_threshold:=1.5")
    assert result.returncode == 2, result.stdout + result.stderr
    assert "iou_threshold" in result.stdout + result.stderr
