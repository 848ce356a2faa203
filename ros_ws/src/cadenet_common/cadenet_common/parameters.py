"""
Parameters defined once, ROS-free: the one source of every node's declarations, YAML and README.

An algorithm's configuration is a frozen dataclass whose fields carry their documentation, range,
choices and whether they may change at run time (:func:`parameter`). :func:`config_parameters`
turns such a class (nested configurations included) into :class:`ParameterSpec` s, which the node
declares (``cadenet_common.ros.parameters``) beside its own node-level specs (topics, model paths);
:func:`config_from_values` builds the configuration back from the declared values. The YAML files
and the README tables are rendered from the same specs (``tools/render_parameters.py``).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping, Sequence


@dataclass(frozen=True)
class ParameterSpec:
    """
    One node parameter.

    ``dynamic`` parameters may be changed on a running node (``ros2 param set``); every other
    parameter is declared read-only, so a set is refused with a reason instead of being ignored.
    """

    name: str
    default: Any
    description: str
    range: tuple | None = None  # noqa: A003 (low, high) for numbers, as ROS names a parameter's range
    choices: Sequence[str] | None = None
    dynamic: bool = False

    def check(self, value) -> None:
        """Raise ValueError naming the parameter if ``value`` is out of range or not a choice."""
        if self.range is not None and not isinstance(value, (bool, str, list, tuple)):
            if not self.range[0] <= value <= self.range[1]:
                raise ValueError(f"parameter {self.name}={value} outside [{self.range[0]}, {self.range[1]}]")
        if self.choices and value not in self.choices:
            raise ValueError(f"parameter {self.name}={value!r} is not one of {list(self.choices)}")


def parameter(default, doc: str, range: tuple | None = None, choices: Sequence[str] | None = None,  # noqa: A002
              dynamic: bool = False, name: str | None = None):
    """Make a dataclass field that is also a node parameter; ``name`` names the parameter if not the field."""
    return dataclasses.field(default=default, metadata={"doc": doc, "range": range, "choices": choices,
                                                        "dynamic": dynamic, "parameter": name})


def _parameter_fields(cls):
    """(field, parameter name) of every parameter field of ``cls``; nested configurations flattened."""
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING and dataclasses.is_dataclass(f.default):
            yield from _parameter_fields(type(f.default))
        elif "doc" in f.metadata:
            yield f, f.metadata.get("parameter") or f.name


def config_parameters(cls) -> list[ParameterSpec]:
    """Return the ParameterSpecs of a configuration dataclass, in field order (nested ones where they sit)."""
    return [ParameterSpec(name, f.default, f.metadata["doc"], f.metadata["range"], f.metadata["choices"],
                          f.metadata["dynamic"]) for f, name in _parameter_fields(cls)]


def check_fields(config) -> None:
    """Range and choice checks of every parameter field of ``config`` (for ``__post_init__``)."""
    for f in dataclasses.fields(config):
        if "doc" in f.metadata:
            ParameterSpec(f.metadata.get("parameter") or f.name, f.default, "", f.metadata["range"],
                          f.metadata["choices"]).check(getattr(config, f.name))


def config_from_values(cls, values, **fixed):
    """
    Return an instance of ``cls`` from parameter values (a mapping or an object with attributes).

    Nested configuration fields are built recursively; ``fixed`` gives fields directly. Raises the
    configuration's own ValueError for inconsistent values.
    """
    get = values.get if isinstance(values, Mapping) else (lambda key, default=None: getattr(values, key, default))
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name in fixed:
            kwargs[f.name] = fixed[f.name]
        elif f.default is not dataclasses.MISSING and dataclasses.is_dataclass(f.default):
            kwargs[f.name] = config_from_values(type(f.default), values)
        elif "doc" in f.metadata:
            name = f.metadata.get("parameter") or f.name
            value = get(name, dataclasses.MISSING)
            if value is not dataclasses.MISSING:
                kwargs[f.name] = value
    return cls(**kwargs)


def values_from_parameter_file(path, node_name: str, specs: Sequence[ParameterSpec],
                               overrides: Mapping[str, Any] | None = None) -> dict:
    """
    Return a node's parameter values as the node would declare them from a ROS 2 parameter file.

    Every spec's default, replaced by the file's ``ros__parameters`` of the sections that apply to
    ``node_name`` (``/**``, ``/**/<node>``, ``<node>``, ``/<node>``, in that order), then by
    ``overrides``; each value checked against its spec (ValueError naming it), unknown names refused
    as rcl would ignore them silently. Lets ROS-free code (an offline evaluator) run exactly the
    configuration a node runs.
    """
    import yaml

    with open(path) as handle:
        document = yaml.safe_load(handle) or {}
    by_name = {spec.name: spec for spec in specs}
    values = {spec.name: spec.default for spec in specs}
    for key in ("/**", f"/**/{node_name}", node_name, f"/{node_name}"):
        section = (document.get(key) or {}).get("ros__parameters") or {}
        values.update(section)
    values.update(overrides or {})
    unknown = sorted(set(values) - set(by_name))
    if unknown:
        raise ValueError(f"{path}: {node_name} declares no parameter(s) {unknown}")
    for name, value in values.items():
        default = by_name[name].default
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = values[name] = float(value)
        if type(value) is not type(default) and not (isinstance(default, list) and isinstance(value, list)):
            raise ValueError(f"{path}: parameter {name}={value!r} is not a {type(default).__name__}")
        by_name[name].check(value)
    return values
