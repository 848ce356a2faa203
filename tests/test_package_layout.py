"""
One job per package.

Every import of another package is declared in package.xml, dependencies run one way (no cycles), a stream imports
only the shared code and the messages, no runtime package reaches the offline side, and every package's tests run.
"""
import ast
import pathlib
import xml.etree.ElementTree as ElementTree

import pytest

SRC = pathlib.Path(__file__).resolve().parents[1] / "ros_ws" / "src"
PACKAGES = sorted(p.name for p in SRC.iterdir() if (p / "package.xml").is_file())
RUNTIME = ("cadenet_common", "cadenet_safety", "cadenet_tracker", "cadenet_quality", "cadenet_experience",
           "cadenet_bag", "cadenet_visualization")
# the paper's threads and the tracker that fuses them: each stands on the shared code and the messages alone
STREAMS = ("cadenet_safety", "cadenet_tracker", "cadenet_quality", "cadenet_experience")
# what serves evaluation, seeding and training only (DAWN, scoring, seed_sed, classifier training)
OFFLINE = ("cadenet_datasets", "cadenet_training", "cadenet_evaluation")
MAX_RUNTIME_LINES = 550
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


def imported_by_module(package: str, module: str) -> set[str]:
    """Top-level names of workspace packages imported by one module of a package (and not the package itself)."""
    names = set()
    for node in ast.walk(ast.parse((SRC / package / package / module).read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return {n for n in names if n in PACKAGES} - {package}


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
                   if p.name.startswith(("evaluate", "benchmark", "panels"))]  # (imports: below)
        assert not offline, f"{package} holds offline evaluation: {offline}"


@pytest.mark.parametrize("package", STREAMS)
def test_a_stream_imports_only_the_shared_code_and_the_messages(package):
    others = {p for p in imported(package) if p in PACKAGES} - {"cadenet_common", "cadenet_msgs"}
    assert not others, f"{package} imports {sorted(others)}: a stream stands on cadenet_common and cadenet_msgs alone"


@pytest.mark.parametrize("package", [p for p in RUNTIME if p != "cadenet_bag"])
def test_no_runtime_package_reaches_the_offline_side(package):
    """
    The streams, the shared code and the live views never need DAWN, scoring or training.

    (The bag tools' make_bag reads DAWN: it turns the dataset into bags.)
    """
    reached = (declared(package) | imported(package)) & set(OFFLINE)
    assert not reached, f"{package} depends on the offline side: {sorted(reached)}"


def test_the_bag_player_needs_nothing_offline():
    reached = imported_by_module("cadenet_bag", "player_node.py") & set(OFFLINE)
    assert not reached, f"bag_player imports {sorted(reached)}"


def test_every_package_with_tests_is_collected():
    """A package's test/ folder is in pytest.ini's testpaths, so `make test` runs it."""
    testpaths = (SRC.parents[1] / "pytest.ini").read_text()
    forgotten = [p for p in PACKAGES if (SRC / p / "test").is_dir() and f"ros_ws/src/{p}/test" not in testpaths]
    assert not forgotten, f"pytest.ini's testpaths lack {forgotten}"


def test_only_the_bringup_and_evaluation_packages_know_the_whole_graph():
    for package in RUNTIME:
        assert "cadenet_bringup" not in declared(package) | imported(package) | imported(package, tests=True)


def test_nothing_imports_another_package_s_node_to_read_its_parameters():
    """Parameters are read from each node's ROS-free declaration module; only its own package imports a node."""
    reaching = []
    for package in PACKAGES:
        folder = SRC / package / package
        for path in folder.rglob("*.py") if folder.is_dir() else ():
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                    top, _, rest = node.module.partition(".")
                    if top in PACKAGES and top != package and rest.endswith("_node"):
                        reaching.append(f"{path.relative_to(SRC)} imports {node.module}")
    assert not reaching, "\n".join(reaching)


@pytest.mark.parametrize("package", RUNTIME + ("cadenet_bringup",))  # the bringup runs the graph: runtime too
def test_no_runtime_file_is_much_over_500_lines(package):
    """A module of a runtime package holds one concern: about 500 lines at most (the issue's bound, with a margin)."""
    long = {p.name: n for p in (SRC / package / package).rglob("*.py")
            if (n := len(p.read_text().splitlines())) > MAX_RUNTIME_LINES}
    assert not long, f"{package}: {long} (over {MAX_RUNTIME_LINES} lines)"
