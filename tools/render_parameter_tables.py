"""Render the README's parameter tables from each node's declared PARAMETERS.

    python tools/render_parameter_tables.py          # rewrite README.md between the markers
    python tools/render_parameter_tables.py --check  # exit 1 if README.md is out of date (a test runs this)

One source of truth: the ParameterSpec lists in the node modules (which the YAML files must match).
"""
import argparse
import importlib
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
BEGIN, END = "<!-- parameters:begin -->", "<!-- parameters:end -->"
NODES = [
    ("safety_node", "cadenet_safety.safety_node", "cadenet_safety/config/safety.yaml"),
    ("quality_node", "cadenet_quality.quality_node", "cadenet_quality/config/quality.yaml"),
    ("experience_node", "cadenet_experience.experience_node", "cadenet_experience/config/experience.yaml"),
    ("tracker_node", "cadenet_safety.tracker_node", "cadenet_safety/config/tracker.yaml"),
    ("bag_player", "cadenet_safety.player_node", "cadenet_safety/config/player.yaml"),
]


def _cell(value) -> str:
    text = repr(value) if isinstance(value, str) else str(value).replace("True", "true").replace("False", "false")
    return text.replace("|", "\\|")


def render() -> str:
    parts = [BEGIN]
    for node, module, yaml_path in NODES:
        try:
            specs = importlib.import_module(module).PARAMETERS
        except (ImportError, AttributeError) as error:
            parts.append(f"\n#### `{node}`\n\n(not available: {error})\n")
            continue
        parts.append(f"\n#### `{node}` (`ros_ws/src/{yaml_path}`)\n")
        parts.append("| parameter | default | meaning |")
        parts.append("|---|---|---|")
        for spec in specs:
            meaning = spec.description.replace("|", "\\|")
            if spec.range is not None:
                meaning += f" (range {spec.range[0]} to {spec.range[1]})"
            if spec.choices:
                meaning += " (one of: " + ", ".join(f"`{c}`" for c in spec.choices) + ")"
            parts.append(f"| `{spec.name}` | `{_cell(spec.default)}` | {meaning} |")
    parts.append("\n" + END)
    return "\n".join(parts)


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--check", action="store_true")
    args = parser.parse_args()
    text = README.read_text()
    if BEGIN not in text or END not in text:
        print(f"{README} lacks the {BEGIN} / {END} markers", file=sys.stderr)
        return 1
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    updated = head + render() + tail
    if args.check:
        if updated != text:
            print("README.md parameter tables are out of date: run python tools/render_parameter_tables.py",
                  file=sys.stderr)
            return 1
        return 0
    README.write_text(updated)
    print(f"updated {README}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
