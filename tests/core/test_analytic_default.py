"""weighting="analytic" defaults to n = 1 of eq. (A.7), in the API, the definition and the
node's defaults alike (benchmarks/analytic_exponent.py is the measurement behind it)."""

from __future__ import annotations

import ast
import math
import pathlib

import numpy as np
import pytest
import yaml

from flrs_core import SEED_GRASPS, api, solve
from flrs_core import flrs as F

ROOT = pathlib.Path(__file__).resolve().parents[2]
Q = np.array([math.cos(math.radians(50)), math.sin(math.radians(50)), 0, 0, 0, 0])


def test_default_exponent_is_one_in_solve_and_in_the_definition():
    g = SEED_GRASPS[4]
    default = solve(g, Q, weighting="analytic")
    np.testing.assert_array_equal(
        default.forces, solve(g, Q, weighting="analytic", analytic_exponent=1).forces
    )
    assert not np.allclose(
        default.forces, solve(g, Q, weighting="analytic", analytic_exponent=3).forces
    )
    ref = F.reference_iteration(g, Q, weighting="analytic")
    np.testing.assert_allclose(ref["forces"][-1], default.forces, rtol=0, atol=1e-12)
    assert F.analytic_pair_weights(np.array([[0.0, 0.6], [0.2, 0.0]]))[0, 1] == pytest.approx(0.4)


def test_node_defaults_agree_with_the_api():
    n = api.FLRS_OPTIONS["analytic_exponent"]
    cfg = yaml.safe_load((ROOT / "config" / "solver_node.yaml").read_text())
    assert cfg["/**"]["ros__parameters"]["flrs"]["analytic_exponent"] == n
    # solver_node imports rclpy, which tests/core does not: read its source.  Its FLRS
    # parameters take their defaults from api.FLRS_OPTIONS (_flrs(name, ...)), so no
    # literal may give flrs.analytic_exponent another one.
    tree = ast.parse((ROOT / "flrs_ros" / "solver_node.py").read_text())
    derived = [
        node
        for node in ast.walk(tree)
        if isinstance(node, ast.Call)
        and getattr(node.func, "id", None) == "_flrs"
        and node.args
        and isinstance(node.args[0], ast.Constant)
        and node.args[0].value == "analytic_exponent"
    ]
    assert len(derived) == 1
    literals = [
        node
        for node in ast.walk(tree)
        if isinstance(node, ast.Call)
        and getattr(node.func, "id", None) == "Param"
        and node.args
        and isinstance(node.args[0], ast.Constant)
        and node.args[0].value == "flrs.analytic_exponent"
    ]
    assert not literals, "flrs.analytic_exponent with a default of its own"
