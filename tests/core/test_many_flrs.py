"""solve_many(method="flrs") in its compiled loop (``_many_kernel.flrs_rows``) against
the user's own loop of ``solve(Grasp(...), Q, method="flrs", ...)``: row for row, bit
for bit, per feature FLRS supports (engagement and padding by engagement 0,
bi-directional contacts, normal force bounds, the rule-base options, several wrenches
per grasp), and that the compiled loop, not Python, answers the rows it can."""

from __future__ import annotations

import numpy as np
import pytest
from test_many import _assert_same, _dataset, _looped

import flrs_core
from flrs_core import FLRSInputError, solve_many
from flrs_core import api as _api


@pytest.fixture
def python_rows(monkeypatch):
    """Counts the rows re-solved through the public ``solve`` (the compiled loop's
    leftovers): a list that receives one entry per call."""
    calls = []
    real = _api.solve

    def counting(*args, **kwargs):
        calls.append(kwargs.get("method"))
        return real(*args, **kwargs)

    monkeypatch.setattr(_api, "solve", counting)
    return calls


def _many_and_loop(P, N, mu, Q, python_rows, squeeze, **kw):
    many = solve_many(P, N, mu, Q, method="flrs", **kw)
    leftovers = len(python_rows)
    _assert_same(many, _looped(P, N, mu, Q, method="flrs", **kw), squeeze=squeeze)
    return many, leftovers


@pytest.mark.parametrize("m", [3, 4, 7])
def test_default_options_match_looped_solve_and_run_compiled(m, python_rows):
    # one-sided grasps: wrenches outside the range (left to solve, which asks the exact
    # solver's verdict) beside converged and not converged rows
    P, N, mu, Q = _dataset(80, m, seed=40 + m, one_sided_fraction=0.5)
    many, leftovers = _many_and_loop(P, N, mu, Q, python_rows, squeeze=True)
    assert many.forces.shape == (80, m, 3) and many.status.shape == (80,)
    assert set(many.method.tolist()) == {"flrs"}
    assert "converged" in set(many.status.tolist())
    # the loop answered most rows itself: only out-of-range wrenches went to solve
    assert leftovers < 80 // 2


def test_every_row_compiled_on_spread_grasps(python_rows):
    P, N, mu, Q = _dataset(60, 5, seed=3, one_sided_fraction=0.0)
    many, leftovers = _many_and_loop(P, N, mu, Q, python_rows, squeeze=True)
    statuses = set(many.status.tolist())
    assert "converged" in statuses
    assert leftovers == int(np.sum(many.status == "infeasible"))


def test_several_wrenches_per_grasp_and_one_for_all(python_rows):
    P, N, mu, _ = _dataset(25, 4, seed=6)
    Q = np.random.default_rng(9).uniform(-1, 1, size=(25, 7, 6))
    many, _ = _many_and_loop(P, N, mu, Q, python_rows, squeeze=False)
    assert many.forces.shape == (25, 7, 4, 3) and many.status.shape == (25, 7)
    one = solve_many(P, N, mu, Q[0, 0], method="flrs")
    _assert_same(
        one, _looped(P, N, mu, np.broadcast_to(Q[0, 0], (25, 6)), method="flrs"), squeeze=True
    )


def test_engagement_padding_and_bidirectional(python_rows):
    P, N, mu, Q = _dataset(60, 6, seed=8, one_sided_fraction=0.0)
    s = np.ones((60, 6))
    s[::2, 4:] = 0.0  # every other grasp is a 4-contact grasp padded to 6
    s[1::3, 0] = 0.3  # partly engaged (appendix A.1)
    b = np.zeros((60, 6), bool)
    b[::5, 1] = True  # appendix A.3
    many, _ = _many_and_loop(P, N, mu, Q, python_rows, True, engagement=s, bidirectional=b)
    assert np.all(many.forces[::2, 4:] == 0.0)
    assert "converged" in set(many.status[::5].tolist())


def test_force_bounds_per_grasp_and_for_all(python_rows):
    P, N, mu, Q = _dataset(50, 4, seed=31, one_sided_fraction=0.2)
    lo = np.zeros((50, 4))
    lo[::2] = 0.05  # half the grasps bounded below, half not (the default tables)
    hi = np.array([3.0, np.inf, 2.0, np.inf])
    many, _ = _many_and_loop(
        P, N, mu, Q, python_rows, True, min_normal_force=lo, max_normal_force=hi
    )
    fn = np.einsum("kmi,kmi->km", many.forces, N / np.linalg.norm(N, axis=2, keepdims=True))
    ok = many.converged
    assert ok.any()
    assert np.all(fn[ok] <= hi + 1e-9) and np.all(fn[ok][::2] >= -1e-9)


@pytest.mark.parametrize(
    "options",
    [
        dict(rule_base="tuned"),
        dict(weighting="analytic", analytic_exponent=3),
        dict(extrapolate=False, apply_c_max=True),
        dict(relative_offset=True, convergence_offset=0.01, stability_offset=0.02),
        dict(max_iterations=2),  # not converged rows
        dict(
            rule_base=np.full((7, 7), 4),
            input_centers=np.linspace(-1, 1, 7),
            output_singletons=np.linspace(-1, 1, 7),
            output_areas=np.linspace(0.5, 1.5, 7),
        ),
    ],
    ids=["tuned", "analytic", "no-extrapolation-cmax", "offsets", "two-iterations", "arrays"],
)
def test_rule_base_and_iteration_options(options, python_rows):
    P, N, mu, Q = _dataset(40, 4, seed=17, one_sided_fraction=0.2)
    many, _ = _many_and_loop(P, N, mu, Q, python_rows, True, **options)
    if options.get("max_iterations") == 2:
        assert "not_converged" in set(many.status.tolist())


def test_auto_offset_goes_grasp_by_grasp_and_matches(python_rows):
    P, N, mu, Q = _dataset(12, 4, seed=5)
    _many_and_loop(P, N, mu, Q, python_rows, True, convergence_offset="auto")


def test_workers_do_not_change_the_results():
    P, N, mu, Q = _dataset(1100, 4, seed=21)
    one = solve_many(P, N, mu, Q, method="flrs", workers=1)
    two = solve_many(P, N, mu, Q, method="flrs", workers=2)
    for a, b in zip(one, two):
        np.testing.assert_array_equal(a, b)
    assert not one.forces.flags.writeable


def test_refusals_name_the_problem():
    P, N, mu, Q = _dataset(10, 4, seed=1)
    with pytest.raises(FLRSInputError, match="history=True is not supported by solve_many"):
        solve_many(P, N, mu, Q, method="flrs", history=True)
    with pytest.raises(FLRSInputError, match="unknown option for method 'flrs'"):
        solve_many(P, N, mu, Q, method="flrs", cone_shift=0.1)
    with pytest.raises(FLRSInputError, match="analytic_exponent"):
        solve_many(P, N, mu, Q, method="flrs", analytic_exponent=2)
    with pytest.raises(FLRSInputError, match="soft-finger"):
        solve_many(P, N, mu, Q, method="flrs", torsional_friction=0.1)
    P3 = P.copy()
    P3[4, 1] = P3[4, 0]  # coincident contacts: Grasp's own check, named by row
    with pytest.raises(FLRSInputError, match=r"grasp 4: .*coincide"):
        solve_many(P3, N, mu, Q, method="flrs")


def test_no_kernel_compiles_after_warmup():
    flrs_core.warmup()
    before = flrs_core.kernel_counts()[0]
    P, N, mu, Q = _dataset(20, 5, seed=12, one_sided_fraction=0.6)
    ro = P.copy()
    ro.setflags(write=False)
    solve_many(ro, N.astype(np.float32), mu[:, :1], Q[0], method="flrs", max_normal_force=4.0)
    solve_many(P, N, 0.5, np.ones((20, 2, 6)), method="flrs", workers=2, rule_base="tuned")
    assert flrs_core.kernel_counts()[0] == before
