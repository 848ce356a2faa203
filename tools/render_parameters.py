"""
Render every node's parameter file and the READMEs' parameter tables from the nodes' declarations.

    python tools/render_parameters.py          # rewrite the YAML files, docs/parameters.md and the package READMEs
    python tools/render_parameters.py --check  # exit 1 if any of them is out of date (a test runs this)

One source of truth: the ParameterSpec lists the nodes declare (``PARAMETERS`` of each node module,
built from the algorithms' configuration dataclasses where they have one). ``docs/parameters.md`` holds every
node's table, each package's README (``ros_ws/src/<package>/README.md``) the tables of its own nodes,
both between the ``<!-- parameters:begin -->`` / ``<!-- parameters:end -->`` markers; the text around
the markers is written by hand. A declaration module with ``PARAMETER_PRESETS`` (name -> description and values)
also gets one parameter file per preset, ``config/presets/<name>.yaml``, with every value the preset sets: it is
layered over the node's own file (``cadenet_launch --preset NODE=NAME``). Run it inside ``source ./setup.sh`` (the
declaration modules, ROS-free, are read from the built workspace; no node module is imported).
"""
import argparse
import ast
import importlib
import importlib.util
import json
import math
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
SRC = ROOT / "ros_ws" / "src"
ALL_TABLES = ROOT / "docs" / "parameters.md"  # every node's table
PACKAGE_README = "README.md"  # ros_ws/src/<package>/README.md: the tables of that package's nodes
BEGIN, END = "<!-- parameters:begin -->", "<!-- parameters:end -->"
# node name, its ROS-free declaration module, package (its config/<file> and the table in its README.md are
# written), and the node's own module, whose docstring heads its YAML file
NODES = [
    ("safety_node", "cadenet_safety.node_parameters", "cadenet_safety", "safety.yaml",
     "cadenet_safety.safety_node"),
    ("quality_node", "cadenet_quality.node_parameters", "cadenet_quality", "quality.yaml",
     "cadenet_quality.quality_node"),
    ("experience_node", "cadenet_experience.node_parameters", "cadenet_experience", "experience.yaml",
     "cadenet_experience.experience_node"),
    ("tracker_node", "cadenet_tracker.node_parameters", "cadenet_tracker", "tracker.yaml",
     "cadenet_tracker.tracker_node"),
    ("bag_player", "cadenet_bag.node_parameters", "cadenet_bag", "player.yaml",
     "cadenet_bag.player_node"),
    ("overlay_node", "cadenet_visualization.overlay_parameters", "cadenet_visualization", "overlay.yaml",
     "cadenet_visualization.overlay_node"),
    ("foxglove_bridge", "cadenet_visualization.foxglove_parameters", "cadenet_visualization", "foxglove_bridge.yaml",
     "cadenet_visualization.foxglove_node"),
]


def yaml_value(value) -> str:
    """Return a YAML scalar or flow list that every YAML 1.1 parser (PyYAML, rcl's libyaml) reads back as is."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isinf(value) or math.isnan(value):
            raise ValueError(f"parameter default {value} cannot be written to YAML")
        text = repr(value)
        if "e" in text and "." not in text.split("e")[0]:  # 1e-06 is a string to YAML 1.1; 1.0e-06 a float
            mantissa, exponent = text.split("e")
            text = f"{mantissa}.0e{exponent}"
        return text
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(yaml_value(v) for v in value) + "]"
    if isinstance(value, str):
        return json.dumps(value)
    return str(value)


def specs_of(module: str):
    return importlib.import_module(module).PARAMETERS


def _meaning(spec) -> str:
    text = spec.description
    if spec.range is not None:
        text += f" [{spec.range[0]}, {spec.range[1]}]"
    if spec.choices:
        text += " (one of: " + ", ".join(spec.choices) + ")"
    return text


def node_summary(node_module: str) -> str:
    """Return the first paragraph of the node module's docstring, read without importing the node (nor rclpy)."""
    origin = importlib.util.find_spec(node_module).origin
    return (ast.get_docstring(ast.parse(pathlib.Path(origin).read_text())) or "").strip().split("\n\n")[0]


def render_yaml(node: str, module: str, node_module: str) -> str:
    doc = node_summary(node_module).replace("\n", " ")
    doc = doc[len(node) + 1:].strip() if doc.startswith(node + ":") else doc
    lines = [f"# {node}: {doc}",
             "# Every parameter the node declares, with its default. Generated from the node's declarations by",
             "# tools/render_parameters.py: edit those, then rerun it. [run time]: may be changed on the running",
             "# node (ros2 param set); every other parameter is read-only once the node runs.",
             f"/**/{node}:  # any namespace (cadenet_launch --namespace)",
             "  ros__parameters:"]
    for spec in specs_of(module):
        flag = " [run time]" if spec.dynamic else ""
        lines.append(f"    {spec.name}: {yaml_value(spec.default)}  # {_meaning(spec)}{flag}")
    return "\n".join(lines) + "\n"


def render_preset(node: str, package: str, file: str, name: str, description: str, values: dict) -> str:
    lines = [f"# {node} preset {name}: {description}.",
             f"# Layered over {file} (later files win): cadenet_launch --preset {node}={name}, or",
             f"# ros2 run {package} {node} --ros-args --params-file .../{file} --params-file .../presets/{name}.yaml",
             "# Generated by tools/render_parameters.py from the node's declarations: edit those, then rerun it.",
             f"/**/{node}:",
             "  ros__parameters:"]
    lines += [f"    {key}: {yaml_value(value)}" for key, value in values.items()]
    return "\n".join(lines) + "\n"


def preset_files(node: str, module: str, package: str, file: str) -> dict[pathlib.Path, str]:
    presets = getattr(importlib.import_module(module), "PARAMETER_PRESETS", {})
    return {SRC / package / "config" / "presets" / f"{name}.yaml": render_preset(node, package, file, name, *entry)
            for name, entry in presets.items()}


def _cell(value) -> str:
    return yaml_value(value).replace("|", "\\|")


def render_tables(nodes, heading: str = "####") -> str:
    """Return the parameter tables of ``nodes`` (rows of NODES) between the markers, each under a ``heading``."""
    parts = [BEGIN]
    for node, module, package, file, _ in nodes:
        parts.append(f"\n{heading} `{node}` (`ros_ws/src/{package}/config/{file}`)\n")
        parts.append("| parameter | default | run time | meaning |")
        parts.append("|---|---|---|---|")
        for spec in specs_of(module):
            meaning = spec.description.replace("|", "\\|")
            if spec.range is not None:
                meaning += f" (range {spec.range[0]} to {spec.range[1]})"
            if spec.choices:
                meaning += " (one of: " + ", ".join(f"`{c}`" for c in spec.choices) + ")"
            parts.append(f"| `{spec.name}` | `{_cell(spec.default)}` | {'yes' if spec.dynamic else ''} | {meaning} |")
    parts.append("\n" + END)
    return "\n".join(parts)


def with_tables(path: pathlib.Path, tables: str) -> str:
    """Return the text of the Markdown file ``path`` with ``tables`` in place of what stands between its markers."""
    text = path.read_text() if path.is_file() else ""
    if BEGIN not in text or END not in text:
        raise SystemExit(f"{path.relative_to(ROOT)} is missing or lacks the {BEGIN} / {END} markers")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return head + tables + tail


def outputs() -> dict[pathlib.Path, str]:
    """Every generated file and its content."""
    files = {SRC / package / "config" / file: render_yaml(node, module, node_module)
             for node, module, package, file, node_module in NODES}
    for node, module, package, file, _ in NODES:
        files.update(preset_files(node, module, package, file))
    files[ALL_TABLES] = with_tables(ALL_TABLES, render_tables(NODES, heading="###"))
    for package in dict.fromkeys(row[2] for row in NODES):  # each package once, in NODES' order
        path = SRC / package / PACKAGE_README
        files[path] = with_tables(path, render_tables([n for n in NODES if n[2] == package], heading="###"))
    return files


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().split("\n")[0])
    parser.add_argument("--check", action="store_true", help="only report files that are out of date")
    args = parser.parse_args()
    stale = []
    generated = outputs()
    for path, content in generated.items():
        current = path.read_text() if path.is_file() else None
        if current == content:
            continue
        stale.append(path)
        if not args.check:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(content)
            print(f"updated {path.relative_to(ROOT)}")
    for path in sorted({p for row in NODES for p in (SRC / row[2] / "config" / "presets").glob("*.yaml")}):
        if path not in generated:  # a preset no longer declared
            stale.append(path)
            if not args.check:
                path.unlink()
                print(f"removed {path.relative_to(ROOT)}")
    if args.check and stale:
        print("out of date (run python tools/render_parameters.py): "
              + ", ".join(str(p.relative_to(ROOT)) for p in stale), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
