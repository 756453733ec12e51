"""The nodes' parameter tables: solver option defaults are flrs_core's, and the packaged
YAML files agree with the tables (every key known, every value the default unless
listed below with the reason it differs)."""

from __future__ import annotations

import inspect
from pathlib import Path

import pytest
import yaml

from flrs_core import exact
from flrs_core.api import FLRS_OPTIONS
from flrs_ros import load_generator_node, solver_node, wrench_teleop_node
from flrs_ros.node_base import defaults
from flrs_ros.params import _flatten

CONFIG = Path(__file__).resolve().parents[2] / "config"

#: (file, key) -> why the file's value is not the table's default.  Empty today: every
#: value in the files is the built-in default, written out for the reader.
DELIBERATELY_DIFFERENT: dict = {}

TABLES = [
    pytest.param(solver_node.PARAMETERS, "solver_node.yaml", id="solver_node"),
    pytest.param(load_generator_node.PARAMETERS, "load_generator_node.yaml", id="load_generator"),
]


def _yaml_parameters(filename: str) -> dict:
    doc = yaml.safe_load((CONFIG / filename).read_text(encoding="utf-8"))
    assert list(doc) == ["/**"], f"{filename}: keyed /** so that it serves any namespace"
    out: dict = {}
    _flatten("", doc["/**"]["ros__parameters"], out)
    return out


@pytest.mark.parametrize("table, filename", TABLES)
def test_every_key_of_the_yaml_is_a_parameter_of_the_node(table, filename):
    unknown = set(_yaml_parameters(filename)) - set(defaults(table))
    assert not unknown, f"{filename} sets parameters the node does not have: {sorted(unknown)}"


@pytest.mark.parametrize("table, filename", TABLES)
def test_every_value_of_the_yaml_is_the_default_or_says_why_not(table, filename):
    table_defaults = defaults(table)
    for key, value in _yaml_parameters(filename).items():
        if (filename, key) in DELIBERATELY_DIFFERENT:
            assert value != table_defaults[key], f"{key} is no longer different: unlist it"
            continue
        default = table_defaults[key]
        assert value == default, f"{filename}: {key} = {value!r}, the node's default {default!r}"
        # The same parameter type, or rclpy refuses the file's value at declaration.
        assert type(value) is type(default), f"{filename}: {key} has another type"


def test_the_solver_yaml_sets_every_solver_option():
    """The file is the reader's list of the solver's options: none may be missing."""
    keys = set(_yaml_parameters("solver_node.yaml"))
    options = {p.name for p in solver_node.PARAMETERS if p.name.startswith(("flrs.", "exact."))}
    assert options <= keys, sorted(options - keys)


def test_solver_option_defaults_are_flrs_cores():
    d = solver_node.DEFAULTS
    flrs = [name.removeprefix("flrs.") for name in d if name.startswith("flrs.")]
    assert len(flrs) == 6
    for name in flrs:
        assert d[f"flrs.{name}"] == FLRS_OPTIONS[name], name
        assert type(d[f"flrs.{name}"]) is type(FLRS_OPTIONS[name]), name
    optimal = inspect.signature(exact.solve_optimal).parameters
    assert d["exact.cone_shift"] == optimal["cone_shift"].default
    assert d["exact.max_iterations"] == optimal["max_iterations"].default == exact.MAX_ITERATIONS
    clarabel = inspect.signature(exact.solve_clarabel).parameters
    assert d["exact.cone_shift"] == clarabel["cone_shift"].default


@pytest.mark.parametrize(
    "table",
    [solver_node.PARAMETERS, load_generator_node.PARAMETERS, wrench_teleop_node.PARAMETERS],
)
def test_every_parameter_has_a_plain_type_a_description_and_a_fitting_range(table):
    names = [p.name for p in table]
    assert len(names) == len(set(names))
    for p in table:
        assert isinstance(p.default, (bool, int, float, str, list)), p.name
        assert p.description, p.name
        d = p.descriptor()
        if p.range is None:
            assert not d.floating_point_range and not d.integer_range, p.name
            continue
        low, high = p.range
        assert low <= p.default <= high, f"{p.name}: default outside its range"
        if isinstance(p.default, int):
            assert d.integer_range and not d.floating_point_range, p.name
        else:
            assert d.floating_point_range and not d.integer_range, p.name
