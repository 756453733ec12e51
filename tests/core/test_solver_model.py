"""flrs_core.Solver with the contact model of issue #14: what each method does with
soft fingers and normal force bounds is decided at set-up, and a Solver answers what
solve() / solve_batch() answer, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from flrs_core import FLRSInputError, Grasp, Solver, Status, solve, solve_batch, wrench_capacity

P = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0]])
N = -P
Q = np.array([0.1, 0.2, 0.3, 0.0, 0.0, 0.01])
QS = np.array([Q, 2 * Q, [0.0, 0.0, 0.5, 0.0, 0.02, 0.0]])


def soft_grasp():
    return Grasp(P, N, 0.5, torsional_friction=[0.0, 0.01, 0.02, 0.0])


def bounded_grasp(ceiling=5.0):
    return Grasp(P, N, 0.5, min_normal_force=0.05, max_normal_force=ceiling)


def assert_same(a, b):
    for name in ("forces", "friction_margin", "torques", "dual", "certificate"):
        x, y = getattr(a, name), getattr(b, name)
        if x is None or y is None:
            assert x is None and y is None, name
        else:
            np.testing.assert_array_equal(x, y, err_msg=name)
    assert (a.status, a.method, a.requested_method, a.message, a.fallbacks) == (
        b.status,
        b.method,
        b.requested_method,
        b.message,
        b.fallbacks,
    )


def test_flrs_solver_refuses_soft_fingers_at_set_up_and_update_keeps_it():
    with pytest.raises(FLRSInputError, match=r"soft-finger contacts \(contact 1 has"):
        Solver(soft_grasp(), "flrs")
    s = Solver(bounded_grasp(), "flrs")
    before = s.solve(Q)
    with pytest.raises(FLRSInputError, match="soft-finger"):
        s.update(soft_grasp())
    assert s.grasp.has_force_bounds and not s.grasp.has_soft_contacts  # left as it was
    assert_same(s.solve(Q), before)


def test_auto_solver_on_soft_fingers_is_the_exact_solver_and_says_so():
    g = soft_grasp()
    s = Solver(g, "auto")
    r = s.solve(Q)
    assert r.converged and r.method == "optimal" and r.requested_method == "auto"
    assert r.message.startswith("FLRS skipped: it does not handle soft fingers")
    assert np.any(r.torques != 0.0)  # the soft fingers carry part of the moment
    assert_same(solve(g, Q, method="auto"), r)  # cold, as the Solver's first solve
    b = Solver(g, "auto").solve_batch(QS)
    assert b.requested_method == "auto" and b.torques.shape == (3, 4)
    assert all(m.startswith("FLRS skipped") for m in b.messages)
    np.testing.assert_array_equal(b.forces[0], r.forces)
    np.testing.assert_array_equal(b.torques[0], r.torques)
    np.testing.assert_array_equal(solve_batch(g, QS, method="auto").torques, b.torques)
    # the Solver's warm start: its next solve starts from r's dual
    assert_same(s.solve(2 * Q), solve(g, 2 * Q, method="auto", fallback_options={"warm_start": r}))


def test_auto_solver_switches_route_on_update():
    s = Solver(bounded_grasp(), "auto")
    assert not s.solve(Q).message.startswith("FLRS skipped")
    s.update(soft_grasp())
    assert s.solve(Q).message.startswith("FLRS skipped")
    s.update(bounded_grasp())
    assert s.solve(Q).method in ("flrs", "optimal")
    assert not s.solve(Q).message.startswith("FLRS skipped")


def test_bounded_flrs_messages_name_the_bounds_and_auto_falls_back():
    tight = Grasp(P, N, 0.5, max_normal_force=1e-3)  # the ceilings cannot hold Q
    r = Solver(tight, "flrs", max_iterations=5).solve(Q)
    assert r.status is not Status.CONVERGED
    assert "outside its cone or bounds by" in r.message, r.message
    b = solve_batch(tight, QS, method="flrs", max_iterations=5)
    assert b.messages[0] == r.message
    a = Solver(tight, "auto").solve(Q)
    assert a.method != "flrs" and a.fallbacks == 1 and a.message.startswith("FLRS not converged")
    assert a.status is Status.INFEASIBLE and a.certificate is not None


def test_capacity_option_of_a_solver():
    g = bounded_grasp()
    cap = wrench_capacity(g, Q)
    assert np.isfinite(cap) and cap > 1.0
    for method in ("flrs", "optimal", "clarabel", "auto"):
        s = Solver(g, method, capacity=True)
        r = s.solve(Q)
        assert r.capacity == cap, method
        assert_same(r, solve(g, Q, method=method, capacity=True))
        assert np.isnan(Solver(g, method, capacity=False).solve(Q).capacity)
        with pytest.raises(FLRSInputError, match="capacity=True is not supported by solve_batch"):
            s.solve_batch(QS)
    shifted = Solver(g, "optimal", capacity=True, cone_shift=0.1).solve(Q)
    assert shifted.capacity == wrench_capacity(g, Q, cone_shift=0.1) != cap
    with pytest.raises(FLRSInputError, match="capacity"):
        Solver(g, "flrs", capacity="yes")


def test_exact_solver_refuses_a_cone_shift_above_a_ceiling_at_set_up():
    g = Grasp(P, N, 0.5, max_normal_force=[5.0, 5.0, 0.1, 5.0])
    with pytest.raises(FLRSInputError, match="cone_shift .* contact 2 .* max_normal_force"):
        Solver(g, "optimal", cone_shift=0.5)
    with pytest.raises(FLRSInputError, match="cone_shift"):
        solve(g, Q, method="optimal", cone_shift=0.5)
    with pytest.raises(FLRSInputError, match="cone_shift .* contact 2"):
        Solver(g, "auto", fallback_options={"cone_shift": 0.5})
