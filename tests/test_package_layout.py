"""
One job per package.

Every import of another package is declared in package.xml, dependencies run one way (no cycles), and no evaluation or
benchmark lives in a runtime package.
"""
import ast
import pathlib
import xml.etree.ElementTree as ElementTree

import pytest

SRC = pathlib.Path(__file__).resolve().parents[1] / "ros_ws" / "src"
PACKAGES = sorted(p.name for p in SRC.iterdir() if (p / "package.xml").is_file())
RUNTIME = ("cadenet_common", "cadenet_safety", "cadenet_tracker", "cadenet_quality", "cadenet_experience",
           "cadenet_bag", "cadenet_visualization")
# ROS packages whose Python modules carry the package's name (message packages, rclpy, ...)
ROS_PYTHON_PACKAGES = {"rclpy", "sensor_msgs", "std_msgs", "diagnostic_msgs", "builtin_interfaces",
                       "rcl_interfaces", "rosgraph_msgs", "ament_index_python", "launch", "launch_ros",
                       "geometry_msgs", "visualization_msgs"}


def declared(package: str) -> set[str]:
    root = ElementTree.parse(SRC / package / "package.xml").getroot()
    return {e.text.strip() for tag in ("depend", "exec_depend", "build_depend") for e in root.iter(tag)}


def imported(package: str, tests: bool = False) -> set[str]:
    """Top-level names of the workspace and ROS packages imported by a package's code (or its tests)."""
    folder = SRC / package / ("test" if tests else package)
    names = set()
    for path in folder.rglob("*.py") if folder.is_dir() else ():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names.add(node.module.split(".")[0])
    return {n for n in names if n in PACKAGES or n in ROS_PYTHON_PACKAGES} - {package}


@pytest.mark.parametrize("package", [p for p in PACKAGES if p != "cadenet_msgs"])
def test_every_import_of_another_package_is_declared(package):
    missing = imported(package) - declared(package)
    assert not missing, f"{package} imports {sorted(missing)} without declaring them in package.xml"


def test_dependencies_run_one_way():
    graph = {p: {d for d in declared(p) if d in PACKAGES} for p in PACKAGES}

    def visit(package, path):
        assert package not in path, "dependency cycle: " + " -> ".join(path + [package])
        for dependency in graph[package]:
            visit(dependency, path + [package])

    for package in PACKAGES:
        visit(package, [])


def test_runtime_packages_hold_no_evaluation():
    for package in RUNTIME:
        offline = [p.name for p in (SRC / package / package).rglob("*.py")
                   if p.name.startswith(("evaluate", "benchmark", "report", "panels"))]
        assert not offline, f"{package} holds offline evaluation: {offline}"
        assert "cadenet_evaluation" not in declared(package) | imported(package)


def test_only_the_bringup_and_evaluation_packages_know_the_whole_graph():
    for package in RUNTIME:
        assert "cadenet_bringup" not in declared(package) | imported(package) | imported(package, tests=True)
