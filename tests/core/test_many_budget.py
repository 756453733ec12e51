"""The exact solver's default iteration budget and solve_many's hand-offs to Python
(docs/design.md, "solve_many's hand-offs to Python").

With a budget of 50 the final plain Newton phase had 3 iterations left after the plain
phase and the continuation (15 + 4 x 8), and the grasps whose optimal dual is huge
(near-infeasible wrenches) ran out there and went to Clarabel.
"""

from __future__ import annotations

import numpy as np
import pytest

from flrs_core import Grasp, exact, solve_many
from flrs_core import _dual_kernel as kern
from flrs_core.datasets import synthetic_grasps
from flrs_core.result import certify


@pytest.fixture(scope="module")
def budgets():
    d = synthetic_grasps(20000, 4, seed=1)
    args = (d.positions, d.normals, d.friction, d.wrenches)
    return d, solve_many(*args, max_iterations=50), solve_many(*args)


def test_default_budget_leaves_the_final_phase_room():
    first = kern.PLAIN_ITERATIONS + kern.TIKHONOV_STAGES * kern.STAGE_ITERATIONS
    assert exact.MAX_ITERATIONS - first >= 50


def test_a_larger_budget_changes_no_row_the_smaller_one_settled(budgets):
    """Rows the kernel settles within 50 iterations are bit for bit the same with 100:
    the phases take the same min(budget, ...) iterations until a row is settled."""
    _, r50, r100 = budgets
    both = (r50.method == "optimal") & (r100.method == "optimal")
    assert both.sum() >= 19_900
    np.testing.assert_array_equal(r50.forces[both], r100.forces[both])
    np.testing.assert_array_equal(r50.status[both], r100.status[both])
    np.testing.assert_array_equal(r50.iterations[both], r100.iterations[both])
    np.testing.assert_array_equal(r50.residual[both], r100.residual[both])


def test_rows_the_larger_budget_settles_are_verified_and_agree_with_clarabel(budgets):
    """Rows that went to Clarabel with 50 iterations and that the kernel settles with 100:
    the same status, converged forces that pass certify and agree with Clarabel's."""
    d, r50, r100 = budgets
    settled = np.flatnonzero((r50.method != "optimal") & (r100.method == "optimal"))
    assert settled.size >= 10, settled
    assert (r100.method != "optimal").sum() <= 6
    for i in settled:
        assert r100.status[i] == r50.status[i], i
        assert r100.iterations[i] > 50
        if r100.status[i] != "converged":
            continue
        g = Grasp(d.positions[i], d.normals[i], d.friction[i])
        assert certify(g, d.wrenches[i], r100.forces[i])[0], i
        scale = np.abs(r50.forces[i]).max()
        np.testing.assert_allclose(r100.forces[i], r50.forces[i], rtol=0, atol=1e-5 * scale)
