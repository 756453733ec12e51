"""Tests of the exact minimum-norm solvers (flrs_core.exact, flrs_core._dual_kernel).

The reference is Clarabel (interior point) on the same SOCP.  Certificates of
infeasibility are checked here independently, from the definition of the polar cone.
"""

from __future__ import annotations

import math
import pickle

import _reliability_helpers as H
import numpy as np
import pytest

import flrs_core
from flrs_core import _dual_kernel as kern
from flrs_core import _grasp_kernel as tables
from flrs_core import _model_layout as layout
from flrs_core import _result_pages as pages
from flrs_core import exact
from flrs_core.api import solve, solve_batch
from flrs_core.errors import FLRSInputError
from flrs_core.grasp import SEED_GRASPS, Grasp
from flrs_core.random_grasps import random_instances
from flrs_core.result import BatchResult, Status, certify

MS = range(2, 11)
PER_M = 30


def _wrench_of(grasp, F):
    return grasp.grasp_matrix @ np.asarray(F).reshape(-1)


def _cone_violation(grasp, F, shift=0.0):
    """Largest ``||f_t|| - mu (f_n - c s)`` over uni-directional engaged contacts [N]."""
    worst = 0.0
    for i in range(grasp.m):
        if grasp.bidirectional[i] or grasp.engagement[i] == 0.0:
            continue
        n = grasp.normals[i]
        f = F[i] - shift * grasp.engagement[i] * n
        fn = f @ n
        worst = max(worst, np.linalg.norm(f - fn * n) - grasp.friction[i] * fn)
    return worst


def _verify_certificate(grasp, Q, d, shift=0.0, rtol=1e-8):
    """Independent check of a Farkas certificate ``d`` (6,).

    For K = {f: ||f_t|| <= mu f_n} the polar is {y: mu ||y_t|| <= -y_n}.  With the apex
    shifted to c s_i n_i, ``d`` proves infeasibility when every ``y_i = W_i^T d`` is in
    the polar (``y_i = 0`` for bi-directional contacts, anything for disengaged ones) and
    ``d.Q > sum_i c s_i n_i.y_i``.
    """
    d = np.asarray(d, dtype=float)
    assert d.shape == (6,) and np.isclose(np.linalg.norm(d), 1.0)
    W = grasp.grasp_matrix
    gamma = d @ Q
    violations = []
    for i in range(grasp.m):
        if grasp.engagement[i] == 0.0:
            continue
        y = W[:, 3 * i : 3 * i + 3].T @ d
        if grasp.bidirectional[i]:
            violations.append(np.linalg.norm(y))
            continue
        n = grasp.normals[i]
        yn = y @ n
        violations.append(max(0.0, grasp.friction[i] * np.linalg.norm(y - yn * n) + yn))
        gamma -= shift * grasp.engagement[i] * yn
    assert gamma > 0.0, f"d.Q - shift terms = {gamma} is not positive"
    scale = max(np.linalg.norm(Q), shift * np.sqrt(grasp.m))
    assert max(violations, default=0.0) <= rtol * gamma / scale, (violations, gamma)


@pytest.fixture(scope="module")
def solved():
    """(m, instance, optimal result, clarabel result) for a few hundred random instances."""
    out = []
    for m in MS:
        for inst in random_instances(seed=11, m=m, count=PER_M):
            r = exact.solve_optimal(inst.grasp, inst.wrench)
            rc = exact.solve_clarabel(inst.grasp, inst.wrench)
            out.append((m, inst, r, rc))
    return out


def test_random_instances_cover_feasible_and_infeasible(solved):
    status = [r.status for _, _, r, _ in solved]
    assert len(solved) == len(MS) * PER_M
    assert status.count(Status.CONVERGED) > 100
    assert status.count(Status.INFEASIBLE) > 50
    assert set(status) <= {Status.CONVERGED, Status.INFEASIBLE}


def test_agrees_with_clarabel_on_feasible_instances(solved):
    compared = 0
    for m, inst, r, rc in solved:
        if rc.status is not Status.CONVERGED:
            continue
        compared += 1
        g, Q = inst.grasp, inst.wrench
        assert r.status is Status.CONVERGED, (m, r.message)
        scale = max(np.linalg.norm(Q), r.force_norm)
        assert abs(r.force_norm - rc.force_norm) <= 1e-6 * rc.force_norm, (
            m,
            r.force_norm,
            rc.force_norm,
        )
        assert np.linalg.norm(_wrench_of(g, r.forces) - Q) <= 1e-9 * scale
        assert _cone_violation(g, r.forces) <= 1e-9 * scale
        # The minimum-norm force is unique (strictly convex objective).  When Clarabel
        # only reached "AlmostSolved" its forces are accurate to its reduced tolerance:
        # ||F - F*||^2 <= ||F||^2 - ||F*||^2 turns a ~1e-7 norm error into ~1e-3 here.
        atol = (1e-3 if "AlmostSolved" in rc.message else 1e-5) * scale
        assert np.allclose(r.forces, rc.forces, atol=atol), (m, rc.message)
    assert compared > 100


def test_every_converged_result_passes_certify(solved):
    for _, inst, r, _ in solved:
        if r.status is Status.CONVERGED:
            valid, residual, margins, reason = certify(inst.grasp, inst.wrench, r.forces)
            assert valid, reason
            assert np.allclose(margins, r.friction_margin)
            assert r.forces.flags.writeable is False


def test_infeasible_instances_have_verified_certificates(solved):
    seen = 0
    for m, inst, r, rc in solved:
        if rc.status is Status.INFEASIBLE:
            assert r.status is Status.INFEASIBLE, (m, r.message)
        if r.status is Status.INFEASIBLE:
            seen += 1
            assert rc.status is not Status.CONVERGED, (m, rc.message)
            _verify_certificate(inst.grasp, inst.wrench, r.certificate)
        if rc.status is Status.INFEASIBLE:
            _verify_certificate(inst.grasp, inst.wrench, rc.certificate)
    assert seen > 50


def test_kernel_answers_almost_everything_itself(solved):
    fallbacks = sum(r.fallbacks for _, _, r, _ in solved)
    assert fallbacks <= 0.02 * len(solved)
    for _, _, r, _ in solved:
        assert (r.method == "optimal") == (r.fallbacks == 0)


def test_seed_two_contact_example():
    g = Grasp([[1, 0, 0], [-1, 0, 0]], [[-1, 0, 0], [1, 0, 0]], friction=0.4)
    Q = np.array([1.0, 1.0, 0, 0, 0, 0])
    r = exact.solve_optimal(g, Q)
    assert r.status is Status.CONVERGED and r.method == "optimal"
    np.testing.assert_allclose(r.forces, [[-1.25, 0.5, 0.0], [2.25, 0.5, 0.0]], atol=1e-10)
    rc = exact.solve_clarabel(g, Q)
    np.testing.assert_allclose(rc.forces, r.forces, atol=1e-7)


def test_two_contacts_moment_about_their_axis_is_infeasible():
    g = Grasp([[1, 0, 0], [-1, 0, 0]], [[-1, 0, 0], [1, 0, 0]], friction=0.4)
    assert g.rank == 5
    Q = np.array([0.0, 0.0, 1.0, 0.3, 0.0, 0.0])  # m_x: about the contact axis
    r = exact.solve_optimal(g, Q)
    assert r.status is Status.INFEASIBLE
    np.testing.assert_allclose(np.abs(r.certificate), [0, 0, 0, 1, 0, 0], atol=1e-12)
    _verify_certificate(g, Q, r.certificate)
    # the reachable part is still solved: F produces Q without its m_x
    np.testing.assert_allclose(_wrench_of(g, r.forces), [0, 0, 1, 0, 0, 0], atol=1e-9)
    rc = exact.solve_clarabel(g, Q)
    assert rc.status is Status.INFEASIBLE
    # without the axial moment the same grasp is feasible
    assert exact.solve_optimal(g, np.array([0.0, 0.0, 1.0, 0.0, 0.3, 0.0])).converged


def test_warm_start_same_answer_fewer_iterations():
    g = SEED_GRASPS[5]
    Q0 = np.array([0.3, -1.0, 0.2, 0.05, 0.1, -0.02])
    r = exact.solve_optimal(g, Q0)
    assert r.converged and r.dual is not None
    cold_its, warm_its = [], []
    for k in range(1, 40):
        a = 1e-3 * k
        R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
        Q = np.concatenate([R @ Q0[:3], R @ Q0[3:]])
        cold = exact.solve_optimal(g, Q)
        warm = exact.solve_optimal(g, Q, warm_start=r.dual)
        assert cold.converged and warm.converged
        np.testing.assert_allclose(warm.forces, cold.forces, atol=1e-9)
        cold_its.append(cold.iterations)
        warm_its.append(warm.iterations)
        r = warm
    assert np.mean(warm_its) < np.mean(cold_its)
    assert max(warm_its) <= 3
    # a result works as warm start too, and so does a plain list
    assert exact.solve_optimal(g, Q0, warm_start=r).converged
    assert exact.solve_optimal(g, Q0, warm_start=list(r.dual)).converged


def test_warm_chain_reuses_the_last_evaluation_and_matches_fresh_solves():
    """A warm start equal to the previous dual reuses that solve's evaluation (kernel
    scratch); the answers must meet the same criteria as a fresh warm solve."""
    inst = next(
        i
        for i in random_instances(seed=5, m=7, count=30)
        if exact.solve_optimal(i.grasp, i.wrench).converged
    )
    g, Q0 = inst.grasp, inst.wrench
    r = exact.solve_optimal(g, Q0)
    for k in range(1, 30):
        a = 1e-3 * k
        R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
        Q = np.concatenate([R @ Q0[:3], R @ Q0[3:]])
        S = layout.work(exact.kernel_inputs(g).page[0])  # (the page in use: it is renewed)
        assert S[layout.R_C1, 0] == 1.0  # the previous converged solve left its evaluation
        l0 = r.dual
        r = exact.solve_optimal(g, Q, warm_start=l0)  # reuses it
        assert r.converged and certify(g, Q, r.forces)[0]
        S[layout.R_C1, 0] = 0.0  # forget it: the same solve, evaluated afresh
        fresh = exact.solve_optimal(g, Q, warm_start=l0)
        assert fresh.converged
        np.testing.assert_allclose(r.forces, fresh.forces, atol=1e-9 * np.abs(Q).max())
        np.testing.assert_allclose(r.friction_margin, fresh.friction_margin, atol=1e-9)
        r = exact.solve_optimal(g, Q, warm_start=l0)  # leave the chain's state as it was


def _rotated(Q0, a):
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    return np.concatenate([R @ Q0[:3], R @ Q0[3:]])


def test_results_outlive_their_page_and_are_never_overwritten():
    """Every solve writes into a result slot of its own: results kept across several
    page renewals still hold their own answer, read-only, and a warm chain across a
    renewal stays exact."""
    inst = next(
        i
        for i in random_instances(seed=5, m=4, count=30)
        if exact.solve_optimal(i.grasp, i.wrench).converged
    )
    g, Q0 = inst.grasp, inst.wrench
    steps = 4 * pages.page_slots(g.m) + 7
    Qs = [_rotated(Q0, 1e-3 * k) for k in range(steps)]
    kept, seen = [], set()
    r = exact.solve_optimal(g, Qs[0])
    for Q in Qs:
        r = exact.solve_optimal(g, Q, warm_start=r.dual)
        kept.append(r)
        seen.add(id(exact.kernel_inputs(g).page[0]))
    assert len(seen) >= 3  # the chain crossed at least two renewals
    # pages grow from FIRST_PAGE_SLOTS to page_slots(m) and then stay there
    page = exact.kernel_inputs(g).page
    assert page[1].shape[0] == pages.page_slots(g.m) and page[1].shape[1:] == (g.m, 3)
    fresh = exact.solve_optimal_batch(g, np.array(Qs))  # separate arrays, no slots
    for j, (Q, r) in enumerate(zip(Qs, kept)):
        assert r.converged and certify(g, Q, r.forces)[0], j
        np.testing.assert_allclose(r.forces, fresh.forces[j], atol=1e-8 * np.abs(Q).max())
        for a in (r.forces, r.friction_margin, r.dual):
            assert not a.flags.writeable
            with pytest.raises(ValueError):
                a[0] = 1.0
    # distinct results never share memory
    assert not any(np.shares_memory(kept[j].forces, kept[j + 1].forces) for j in range(steps - 1))


def test_a_grasp_solved_once_costs_a_small_page():
    """Many grasps solved a few times each must not cost a full page apiece."""
    insts = random_instances(seed=8, m=6, count=50)
    for i in insts:
        exact.solve_optimal(i.grasp, i.wrench)
    for i in insts:
        page = exact.kernel_inputs(i.grasp).page
        assert page[1].shape[0] == pages.FIRST_PAGE_SLOTS
        size = (
            layout.model_size(6)
            + layout.PAGE_HEADER
            + pages.FIRST_PAGE_SLOTS * (5 * 6 + layout.SLOT_EXTRA)
        )
        assert page[0].nbytes == 8 * size < 64 * 1024 / 4


def test_threads_never_see_each_others_certificates():
    """The certificate is part of the result slot: a thread proving infeasibility while
    another solves feasible wrenches on the same grasp gets its own proof every time."""
    import sys
    import threading

    insts = random_instances(seed=9, m=5, count=60)
    bad = next(
        i for i in insts if exact.solve_optimal(i.grasp, i.wrench).status is Status.INFEASIBLE
    )
    g = bad.grasp
    good = next(i.wrench for i in insts if exact.solve_optimal(g, i.wrench).converged)
    ref = exact.solve_optimal(g, bad.wrench)
    out = {"bad": [], "good": []}

    def work(name, Q, n):
        for _ in range(n):
            out[name].append(exact.solve_optimal(g, Q))

    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    try:
        threads = [
            threading.Thread(target=work, args=("bad", bad.wrench, 300)),
            threading.Thread(target=work, args=("good", good, 300)),
        ]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
    finally:
        sys.setswitchinterval(old)
    for r in out["bad"]:
        assert r.status is Status.INFEASIBLE and r.method == "optimal" and r.fallbacks == 0
        np.testing.assert_array_equal(r.certificate, ref.certificate)
        assert exact.certificate_quality(g, bad.wrench, r.certificate)[0]
    assert all(r.converged and r.method == "optimal" for r in out["good"])


def test_kernel_refuses_a_model_without_a_valid_page():
    g = SEED_GRASPS[3]
    Q = np.array([0.0, -1.0, 0, 0, 0, 0])
    exact.solve_optimal(g, Q)
    data = exact.kernel_inputs(g)
    dn = pages.dual_newton()
    code, _, _, slot = dn(data.model, Q, exact._COLD, 0.0, 50, 1e-12)  # no page at all
    assert slot == layout.BAD_PAGE and code == layout.CODE_FAILED
    bad = data.page[0].copy()
    bad[layout.model_size(g.m) + 1] *= 1000  # a header claiming more slots than exist
    code, _, _, slot = dn(bad, Q, exact._COLD, 0.0, 50, 1e-12)
    assert slot == layout.BAD_PAGE
    assert exact.solve_optimal(g, Q).converged  # and the real page still works


def test_warm_start_of_any_finite_size_and_the_wrench_limit():
    """A warm start is checked entry by entry (a dual of 1e200 is finite, its squared
    norm is not): the solve still answers, certified.  Wrenches obey solve()'s limit
    (1e50 per component) in the kernel itself."""
    g = SEED_GRASPS[3]
    Q = 1e45 * np.array([0.0, -1.0, 0.2, 0.0, 0.0, 0.0])
    r = exact.solve_optimal(g, Q)
    assert r.converged
    r2 = exact.solve_optimal(g, Q * (1 + 1e-9), warm_start=r.dual)
    assert r2.converged and certify(g, Q * (1 + 1e-9), r2.forces)[0]
    r3 = exact.solve_optimal(g, Q / 1e45, warm_start=1e200 * np.array(r.dual))
    assert r3.status is Status.CONVERGED and certify(g, Q / 1e45, r3.forces)[0]
    with pytest.raises(FLRSInputError) as err:
        exact.solve_optimal(g, Q, warm_start=np.array([np.nan, 0, 0, 0, 0, 0]))
    assert err.value.argument == "warm_start"
    for bad in ([np.inf, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, -1.0000001e50]):
        for fn in (exact.solve_optimal, lambda g, Q, **k: solve(g, Q, method="optimal", **k)):
            with pytest.raises(FLRSInputError) as err:
                fn(g, np.array(bad), warm_start=r.dual)
            assert err.value.argument == "wrench"
    assert exact.solve_optimal(g, np.full(6, 1e50)).status in Status


def test_threads_solving_one_grasp_never_share_a_result_slot():
    import threading

    inst = next(
        i
        for i in random_instances(seed=6, m=5, count=30)
        if exact.solve_optimal(i.grasp, i.wrench).converged
    )
    g, Q0 = inst.grasp, inst.wrench
    out = {}

    def work(t):
        rows = []
        r = exact.solve_optimal(g, Q0)
        for k in range(300):
            Q = _rotated(Q0, 1e-3 * (k + 1000 * t))
            r = exact.solve_optimal(g, Q, warm_start=r.dual)
            rows.append((Q, r))
        out[t] = rows

    threads = [threading.Thread(target=work, args=(t,)) for t in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    for t in range(4):
        for Q, r in out[t]:
            assert r.converged and certify(g, Q, r.forces)[0]
            np.testing.assert_allclose(
                g.grasp_matrix @ r.forces.reshape(-1), Q, atol=1e-9 * max(np.abs(Q).max(), 1.0)
            )


@pytest.mark.parametrize(
    "make",
    [
        lambda Q: Q.astype(">f8"),  # float64 values, other byte order
        lambda Q: Q.astype(np.int64),  # same item size as float64
        lambda Q: Q.astype(np.complex64),  # same item size as float64
        lambda Q: Q.view(np.int64),  # float64 bits read as integers
        lambda Q: Q.reshape(1, 6),  # ndim 2
        lambda Q: np.asarray(Q[0]),  # ndim 0
        lambda Q: np.tile(Q, (2, 1))[:, :6][0],  # a row view: fine as it is
        lambda Q: np.ma.array(Q, mask=[1, 0, 0, 0, 0, 0]),  # a masked entry: refused
        lambda Q: pickle.loads(pickle.dumps(Q)),  # its own float64 dtype object: fine
    ],
)
@pytest.mark.parametrize("where", ["wrench", "warm_start", "result.dual"])
def test_unusual_arrays_never_reach_the_unchecked_kernel_entry(make, where, monkeypatch):
    """Arrays whose dtype is not float64 or whose ndim is not 1 must take the checked
    path: converted when their values are a valid input, refused otherwise - never
    read as raw float64 memory (the unchecked entry only compares item sizes)."""
    entry = pages.dual_newton_unchecked()
    seen = []

    def recording_entry(model, Q, l0, *rest):
        for a in (model, Q, l0):
            assert type(a) is np.ndarray and a.dtype == np.float64 and a.ndim == 1, a
            assert a.dtype.isnative
        seen.append(1)
        return entry(model, Q, l0, *rest)

    monkeypatch.setattr(exact, "_dual_newton_unchecked", recording_entry)
    g = SEED_GRASPS[3]
    Q = np.array([0.0, -1.0, 0.2, 0.01, 0.0, 0.02])
    ref = exact.solve_optimal(g, Q)
    arr = make(Q if where == "wrench" else np.array(ref.dual))
    kwargs = {"warm_start": arr} if where == "warm_start" else {}
    if where == "result.dual":  # a result (say, hand-made) whose dual is that array
        kwargs = {"warm_start": ref._replace(dual=arr)}
    wrench = arr if where == "wrench" else Q
    try:
        r = exact.solve_optimal(g, wrench, **kwargs)
    except FLRSInputError as err:
        assert err.argument == ("warm_start" if where == "result.dual" else where)
        return
    # accepted: the answer is the one for the values the array holds (for a warm
    # start, any start gives the same optimum), not for its bytes read as float64
    values = np.real(np.asarray(wrench)).astype(np.float64).reshape(6)
    expect = exact.solve_optimal(g, values)
    assert seen  # the plain calls did use the unchecked entry
    assert r.status is expect.status
    np.testing.assert_allclose(
        r.forces, expect.forces, rtol=0, atol=1e-8 * max(1.0, np.abs(values).max())
    )


def test_a_result_is_a_warm_start_even_through_solve():
    """``warm_start=result`` (the README's spelling) starts from ``result.dual``; a
    result without one (Clarabel's) starts cold; both through ``solve`` as well."""
    inst = next(
        i
        for i in random_instances(seed=5, m=6, count=30)
        if exact.solve_optimal(i.grasp, i.wrench).converged
    )
    g, Q = inst.grasp, inst.wrench
    cold = exact.solve_optimal(g, Q)
    Q2 = Q * (1 + 1e-4)
    for fn in (
        lambda **k: exact.solve_optimal(g, Q2, **k),
        lambda **k: solve(g, Q2, method="optimal", **k),
    ):
        by_result = fn(warm_start=cold)
        by_dual = fn(warm_start=np.array(cold.dual))
        assert by_result.converged and by_result.iterations == by_dual.iterations
        np.testing.assert_allclose(by_result.forces, by_dual.forces, atol=1e-12)
        assert by_result.iterations < exact.solve_optimal(g, Q2).iterations
        # Clarabel's result carries its multiplier (issue #12): a warm start too
        r = fn(warm_start=exact.solve_clarabel(g, Q))
        assert r.converged and r.iterations < exact.solve_optimal(g, Q2).iterations
        with pytest.raises(FLRSInputError) as err:  # a result is not a dual
            fn(warm_start=cold._replace(dual=cold))
        assert err.value.argument == "warm_start"
    masked = cold._replace(dual=np.ma.array(np.array(cold.dual), mask=[1, 0, 0, 0, 0, 0]))
    with pytest.raises(FLRSInputError) as err:
        solve(g, Q2, method="auto", max_iterations=0, fallback_options={"warm_start": masked})
    assert err.value.argument == "warm_start"


def test_kernel_accepts_any_float_layout_and_converts_other_inputs():
    g = SEED_GRASPS[3]
    Q = np.array([0.0, -1.0, 0, 0, 0, 0])
    ref = exact.solve_optimal(g, Q)
    strided = np.zeros(12)
    strided[::2] = Q
    ro = Q.copy()
    ro.setflags(write=False)
    for w in (strided[::2], ro, Q.astype(np.int64), Q.astype(np.float32), list(Q)):
        r = exact.solve_optimal(g, w, warm_start=ref.dual[::-1][::-1])
        assert r.converged
        np.testing.assert_allclose(r.forces, ref.forces, atol=1e-9)
    with pytest.raises(FLRSInputError) as err:
        exact.solve_optimal(g, Q.reshape(6, 1))
    assert err.value.argument == "wrench"
    with pytest.raises(FLRSInputError) as err:
        exact.solve_optimal(g, Q, warm_start=np.zeros(0))
    assert err.value.argument == "warm_start"
    with pytest.raises(FLRSInputError) as err:
        exact.solve_optimal(g, Q, warm_start=np.zeros(6, dtype=np.int64).reshape(2, 3))
    assert err.value.argument == "warm_start"


def test_disengaged_bidirectional_contact_reports_infinite_margin():
    g = Grasp(
        [[1, 0, 0], [-1, 0, 0], [0, 1, 0]],
        [[-1, 0, 0], [1, 0, 0], [0, -1, 0]],
        friction=0.5,
        engagement=[1.0, 1.0, 0.0],
        bidirectional=[False, False, True],
    )
    Q = np.array([0.0, 0.0, 1.0, 0, 0, 0])
    for r in (exact.solve_optimal(g, Q), exact.solve_optimal_batch(g, Q[None])):
        margins = np.asarray(r.friction_margin).reshape(-1)
        assert np.isinf(margins[2]) and np.all(np.isfinite(margins[:2]))


def test_batch_is_identical_to_single_calls():
    # two contacts: rows without a moment about the contact axis are feasible
    g = Grasp([[1, 0, 0], [-1, 0, 0]], [[-1, 0, 0], [1, 0, 0]], friction=0.4)
    Q = np.random.default_rng(4).uniform(-1, 1, size=(24, 6))
    Q[::2, 3] = 0.0
    b = exact.solve_optimal_batch(g, Q)
    assert isinstance(b, BatchResult) and b.requested_method == "optimal"
    assert b.forces.shape == (24, 2, 3)
    for j in range(24):
        r = exact.solve_optimal(g, Q[j])
        assert b.status[j] == r.status.value
        assert b.converged[j] == r.converged
        assert b.iterations[j] == r.iterations
        assert b.messages[j] == r.message
        assert b.method[j] == r.method and b.fallbacks[j] == r.fallbacks
        np.testing.assert_array_equal(b.forces[j], r.forces)
        np.testing.assert_array_equal(b.friction_margin[j], r.friction_margin)
        np.testing.assert_array_equal(b.duals[j], r.dual)
        if r.status is Status.INFEASIBLE:
            np.testing.assert_array_equal(b.certificates[j], r.certificate)
        else:
            assert not b.certificates[j].any()
    assert not b.converged.all() and b.converged.any()


@pytest.mark.parametrize("method", ["optimal", "auto", "flrs"])
def test_solve_batch_rows_equal_single_solves(method):
    """One batch type for every method; row b is ``solve(grasp, Q[b], method)``."""
    insts = random_instances(seed=3, m=5, count=12)
    g = insts[0].grasp
    Q = np.array([i.wrench for i in insts])
    b = solve_batch(g, Q, method=method)
    assert isinstance(b, BatchResult) and b.requested_method == method and len(b) == 12
    for j in range(12):
        r = solve(g, Q[j], method=method)
        assert b.status[j] == r.status.value and b.converged[j] == r.converged
        assert b.method[j] == r.method and b.fallbacks[j] == r.fallbacks
        assert b.iterations[j] == r.iterations and b.messages[j] == r.message
        np.testing.assert_array_equal(b.forces[j], r.forces)
        np.testing.assert_array_equal(b.friction_margin[j], r.friction_margin)
        cert = np.zeros(6) if r.certificate is None else r.certificate
        np.testing.assert_array_equal(b.certificates[j], cert)
        dual = getattr(r, "dual", None)
        np.testing.assert_array_equal(b.duals[j], np.full(6, np.nan) if dual is None else dual)
    for a in (b.forces, b.status, b.certificates, b.duals, b.fallbacks):
        assert not a.flags.writeable


def test_batch_fallback_rows_are_counted_and_explained():
    insts = [i for i in random_instances(seed=11, m=6, count=10)]
    g = insts[0].grasp
    Q = np.array([i.wrench for i in insts])
    b = exact.solve_optimal_batch(g, Q, max_iterations=0)
    for j in range(len(Q)):
        r = exact.solve_optimal(g, Q[j], max_iterations=0)
        assert b.fallbacks[j] == r.fallbacks and b.method[j] == r.method
        assert b.messages[j] == r.message and b.status[j] == r.status.value
        if r.fallbacks:
            # the row's multiplier (Clarabel's, or the refined kernel's), as solve's
            assert (
                "answered by clarabel" in b.messages[j]
                and b.optimal_verified[j] == r.optimal_verified
            )
            np.testing.assert_array_equal(
                b.duals[j], np.full(6, np.nan) if r.dual is None else r.dual
            )
    assert b.fallbacks.sum() >= 1 and (b.method == "clarabel").sum() == b.fallbacks.sum()


#: Near-degenerate instances (optimal forces 10 to 10^4 times the wrench, optimal dual
#: up to ~1e9) on which the kernel used to run out of iterations and fall back.
HARD = [
    (2024, 3, 30),
    (2024, 6, 75),
    (2025, 3, 66),
    (2025, 5, 162),
    (2025, 6, 126),
    (2025, 7, 85),
    (2025, 10, 6),
    (2025, 10, 172),
    (2026, 9, 55),
    (1, 6, 34),
    (3, 10, 40),
    (4, 5, 92),
    (4, 10, 96),
]


@pytest.mark.parametrize("seed, m, j", HARD)
def test_hard_instances_stay_in_the_kernel(seed, m, j):
    inst = random_instances(seed, m, j + 1)[j]
    r = exact.solve_optimal(inst.grasp, inst.wrench)
    rc = exact.solve_clarabel(inst.grasp, inst.wrench)
    assert r.method == "optimal" and r.fallbacks == 0, r.message
    assert r.status is rc.status
    if r.converged:
        assert abs(r.force_norm - rc.force_norm) <= 1e-6 * rc.force_norm
        assert certify(inst.grasp, inst.wrench, r.forces)[0]
    else:
        _verify_certificate(inst.grasp, inst.wrench, r.certificate)


def test_weights_match_clarabel_and_shift_load():
    g = SEED_GRASPS[4]
    Q = np.array([0.2, -1.0, 0.1, 0.0, 0.05, 0.0])
    base = exact.solve_optimal(g, Q)
    w = np.ones(4)
    j = int(np.argmax(np.linalg.norm(base.forces, axis=1)))
    w[j] = 10.0
    r = exact.solve_optimal(g, Q, weights=w)
    rc = exact.solve_clarabel(g, Q, weights=w)
    assert r.converged and rc.converged
    np.testing.assert_allclose(r.forces, rc.forces, atol=1e-5)
    assert abs(r.force_norm - rc.force_norm) <= 1e-6 * rc.force_norm
    assert np.linalg.norm(r.forces[j]) < np.linalg.norm(base.forces[j])

    def objective(F):
        return float(np.sum(w * np.sum(F**2, axis=1)))

    assert objective(r.forces) <= objective(base.forces) + 1e-12


def test_cone_shift_keeps_forces_inside_the_shifted_cone():
    shift = exact.SEED_CONE_SHIFT
    checked = infeasible = 0
    for inst in random_instances(seed=5, m=4, count=40):
        r = exact.solve_optimal(inst.grasp, inst.wrench, cone_shift=shift)
        rc = exact.solve_clarabel(inst.grasp, inst.wrench, cone_shift=shift)
        if rc.status is Status.CONVERGED:
            assert r.converged
            scale = max(np.linalg.norm(inst.wrench), r.force_norm)
            assert _cone_violation(inst.grasp, r.forces, shift) <= 1e-9 * scale
            assert np.all(r.friction_margin >= inst.grasp.friction * shift - 1e-9 * scale)
            assert abs(r.force_norm - rc.force_norm) <= 1e-6 * rc.force_norm
            checked += 1
        if rc.status is Status.INFEASIBLE:
            assert r.status is Status.INFEASIBLE
        if r.status is Status.INFEASIBLE:
            _verify_certificate(inst.grasp, inst.wrench, r.certificate, shift)
            infeasible += 1
    assert checked > 5 and infeasible > 5
    # the seed's practical Nakamura: squeezing makes a zero wrench need nonzero forces
    g = SEED_GRASPS[3]
    r = exact.solve_optimal(g, np.zeros(6), cone_shift=shift)
    assert r.converged and r.force_norm > 0
    assert np.all(r.friction_margin >= g.friction * shift - 1e-12)


def test_bidirectional_contact_is_unconstrained():
    # three contacts under a plate, pushing up (+z): pulling down is impossible ...
    P = [[1.0, 0, -1], [-1.0, 1, -1], [-1.0, -1, -1]]
    N = [[0, 0, 1.0]] * 3
    down = np.array([0.0, 0.0, -1.0, 0.1, 0.0, 0.0])
    uni = Grasp(P, N, 0.5)
    r = exact.solve_optimal(uni, down)
    assert r.status is Status.INFEASIBLE
    _verify_certificate(uni, down, r.certificate)
    # ... unless the contacts can pull: all bi-directional -> the pseudoinverse solution
    free = Grasp(P, N, 0.5, bidirectional=[True, True, True])
    r = exact.solve_optimal(free, down)
    assert r.converged and np.all(r.friction_margin == np.inf)
    np.testing.assert_allclose(r.forces.reshape(-1), free.pinv @ down, atol=1e-12)
    # one bi-directional contact: agrees with Clarabel
    one = Grasp(P, N, 0.5, bidirectional=[True, False, False])
    r = exact.solve_optimal(one, down)
    rc = exact.solve_clarabel(one, down)
    assert r.status is rc.status
    if r.converged:
        assert abs(r.force_norm - rc.force_norm) <= 1e-6 * rc.force_norm
        assert r.forces[0] @ one.normals[0] < 0  # pulling
    else:
        _verify_certificate(one, down, r.certificate)


def test_engagement_weights_and_disengaged_contacts():
    g = SEED_GRASPS[5]
    Q = np.array([0.0, -1.0, 0.0, 0.0, 0.0, 0.0])
    r_off = exact.solve_optimal(g.with_engagement([1, 1, 1, 1, 0.0]), Q)
    assert r_off.converged
    np.testing.assert_array_equal(r_off.forces[4], 0.0)
    assert certify(g.with_engagement([1, 1, 1, 1, 0.0]), Q, r_off.forces)[0]
    # forces vary smoothly as the engagement goes to zero
    prev = None
    for s in (0.2, 0.1, 0.05, 0.01):
        gs = g.with_engagement([1, 1, 1, 1, s])
        r = exact.solve_optimal(gs, Q)
        rc = exact.solve_clarabel(gs, Q)
        assert r.converged
        np.testing.assert_allclose(r.forces, rc.forces, atol=1e-5)
        assert abs(r.force_norm - rc.force_norm) <= 1e-6 * rc.force_norm
        if prev is not None:
            assert np.linalg.norm(r.forces[4]) <= np.linalg.norm(prev.forces[4]) + 1e-12
        prev = r
    assert np.linalg.norm(prev.forces - r_off.forces) < 0.05


def test_packed_cold_start_data_match_their_definitions():
    """pack_model's closed forms against the definitions: H0 = sum_i w_i^-1 W_i W_i^T
    (engaged contacts), M0 = H0^+, b0 = sum_i s_i W_i n_i (cone contacts), hs = tr H0 / 6."""
    for m in (2, 3, 7):
        for inst in random_instances(seed=21, m=m, count=8):
            d = exact.kernel_inputs(inst.grasp)
            # in the grasp's frame, as the kernel works (flrs_core.frame)
            W = np.asarray(flrs_core.grasp_matrix(inst.grasp.frame.positions)).reshape(6, m, 3)
            kind, s = d.geo[:, 7], d.geo[:, 8]
            H0 = sum(
                d.winv[i] * W[:, i] @ W[:, i].T for i in range(m) if kind[i] != layout.CONTACT_OFF
            )
            b0 = sum(
                s[i] * W[:, i] @ d.geo[i, 3:6] for i in range(m) if kind[i] == layout.CONTACT_CONE
            )
            model = d.model
            M0 = model[layout.O_M0 : layout.O_B0].reshape(6, 6)
            np.testing.assert_allclose(
                M0, np.linalg.pinv(H0, rcond=1e-12, hermitian=True), atol=1e-10 * np.abs(M0).max()
            )
            np.testing.assert_allclose(model[layout.O_B0 : layout.O_GEO], b0, atol=1e-13)
            assert model[layout.O_HS] == pytest.approx(np.trace(H0) / 6, rel=1e-14)


def _tables_by_definition(grasp):
    """kind, default inverse weights, rank and null projector, by numpy from the definitions."""
    s, b = grasp.engagement, grasp.bidirectional
    kind = np.where(
        s == 0, layout.CONTACT_OFF, np.where(b, layout.CONTACT_FREE, layout.CONTACT_CONE)
    )
    on = kind != layout.CONTACT_OFF
    winv = np.zeros(grasp.m)
    if on.any():
        winv[on] = (s[on] / s[on].max()) ** 2
    W = np.asarray(flrs_core.grasp_matrix(grasp.frame.positions)).reshape(6, grasp.m, 3)
    W = W[:, on, :].reshape(6, -1)
    if W.shape[1]:
        U, sv, _ = np.linalg.svd(W, full_matrices=True)
        rank = int(np.sum(sv > 1e-10 * sv[0]))
    else:
        U, rank = np.eye(6), 0
    return kind, winv, rank, U[:, rank:] @ U[:, rank:].T


@pytest.mark.parametrize(
    "case", ["random", "collinear", "one engaged", "none engaged", "tiny engagement"]
)
def test_grasp_tables_match_their_definitions(case):
    """The compiled per-grasp tables (geometry, weights, range split of W) against numpy."""
    rng = np.random.default_rng(3)
    for _ in range(12):
        m = int(rng.integers(2, 9))
        P = rng.normal(size=(m, 3))
        N = rng.normal(size=(m, 3))
        s = np.where(rng.random(m) < 0.2, 0.0, rng.uniform(0.1, 1.0, size=m))
        b = rng.random(m) < 0.25
        if case == "collinear":
            P = np.outer(rng.normal(size=m), rng.normal(size=3)) + rng.normal(size=3)
            s = rng.uniform(0.1, 1.0, size=m)
        elif case == "one engaged":
            s = np.zeros(m)
            s[int(rng.integers(m))] = 0.7
        elif case == "none engaged":
            s = np.zeros(m)
        elif case == "tiny engagement":
            s[0] = 1e-300
        g = Grasp(P, N, rng.uniform(0.2, 1.0, size=m), engagement=s, bidirectional=b)
        geo, winv, pnull, U, rank, model = tables.grasp_tables(
            g.positions,
            g.normals,
            g.friction,
            g.engagement,
            g.bidirectional,
            g.scale,
        )
        fr = g.frame
        np.testing.assert_array_equal(
            model,
            tables.pack_model(
                geo,
                winv,
                pnull,
                g.bidirectional,
                fr.center,
                fr.length,
            ),
        )
        kind, winv_ref, rank_ref, pnull_ref = _tables_by_definition(g)
        # the grasp's frame: centroid of the engaged contacts, a power-of-two length
        on = g.engagement > 0
        sel = g.positions[on] if on.any() else g.positions
        np.testing.assert_allclose(fr.center, sel.mean(axis=0), rtol=1e-14, atol=1e-15)
        d = np.max(np.linalg.norm(sel - fr.center, axis=1)) if on.sum() > 1 else g.scale
        assert fr.length <= d < 2 * fr.length and math.frexp(fr.length)[0] == 0.5
        np.testing.assert_array_equal(geo[:, 0:3], (g.positions - fr.center) / fr.length)
        np.testing.assert_array_equal(geo[:, 3:6], g.normals)
        np.testing.assert_array_equal(geo[:, 6], g.friction)
        np.testing.assert_array_equal(geo[:, 7], kind)
        np.testing.assert_array_equal(geo[:, 8], g.engagement)
        np.testing.assert_allclose(
            winv,
            np.maximum(winv_ref, np.where(kind != layout.CONTACT_OFF, np.finfo(float).tiny, 0.0)),
            rtol=1e-15,
        )
        assert rank == rank_ref
        np.testing.assert_allclose(pnull, pnull_ref, atol=1e-12)
        if rank == 6:
            assert not pnull.any()  # exactly zero: the kernel's rank-deficient flag reads it
        np.testing.assert_allclose(U[:, :rank] @ U[:, :rank].T + pnull, np.eye(6), atol=1e-12)
        expected_rank = {"collinear": 5, "one engaged": 3, "none engaged": 0}.get(case)
        if expected_rank is not None:
            assert rank == expected_rank


def test_gram_test_only_claims_full_rank_where_the_svd_finds_it():
    """_full_rank_by_gram skips the SVD only when W_e certainly has rank 6: on random and
    nearly collinear grasps (deviation 1e-1 .. 1e-13 of the length) it never claims full
    rank where the SVD's rule finds less, and it does claim it for ordinary grasps."""
    rng = np.random.default_rng(8)
    claimed = 0
    for trial in range(600):
        m = int(rng.integers(2, 9))
        if trial % 2:
            d = rng.normal(size=3)
            P = np.outer(rng.normal(size=m), d) + rng.normal(size=3) * 10.0 ** rng.uniform(-3, 3)
            P += rng.normal(size=(m, 3)) * 10.0 ** rng.uniform(-13, -1) * np.linalg.norm(d)
        else:
            P = rng.normal(size=(m, 3)) * 10.0 ** rng.uniform(-3, 3)
        kind = np.where(rng.random(m) < 0.15, layout.CONTACT_OFF, layout.CONTACT_CONE).astype(float)
        on = kind != layout.CONTACT_OFF
        W = np.asarray(Grasp(P, -P + 1e-3, 0.5).grasp_matrix).reshape(6, m, 3)[:, on, :]
        W = W.reshape(6, -1)
        sv = np.linalg.svd(W, compute_uv=False) if W.shape[1] else np.zeros(1)
        svd_rank = int(np.sum(sv > 1e-10 * sv[0])) if sv[0] > 0 else 0
        geo = np.zeros((m, layout.GEO_COLUMNS))
        geo[:, 0:3], geo[:, 7] = P, kind  # (the test holds in any frame: raw positions)
        if on.any() and tables._full_rank_by_gram(geo):
            claimed += 1
            assert svd_rank == 6, (P, sv)
    assert claimed > 200


def test_inverse_weights_follow_the_ratio_of_engagement_squared_to_weight():
    s = np.array([1.0, 0.5, 0.0, 0.25, 1e-200])
    weights = np.array([2.0, 1.0, 3.0, 4.0, 1.0])
    kind = np.array(
        [
            layout.CONTACT_CONE,
            layout.CONTACT_FREE,
            layout.CONTACT_OFF,
            layout.CONTACT_CONE,
            layout.CONTACT_CONE,
        ],
        dtype=float,
    )
    winv = tables.inverse_weights(s, weights, kind)
    r = np.array([1.0 / 2.0, 0.25 / 1.0, 0.0, 0.0625 / 4.0, 0.0])
    np.testing.assert_allclose(winv[:4], r[:4] / r.max(), rtol=1e-15)
    assert winv[2] == 0.0
    assert winv[4] == np.finfo(float).tiny  # underflowed: the smallest normal double
    # every ratio underflows (s ~ 1e-200, weights spanning 1e310): the ratios still hold
    s = np.array([1.0, 1e-200, 1e-200])
    weights = np.array([1e300, 1e-10, 1e-10])
    winv = tables.inverse_weights(s, weights, np.zeros(3))
    assert np.all(np.isfinite(winv))
    np.testing.assert_allclose(winv, [1.0, 1e-90, 1e-90], rtol=1e-12)


def test_generalized_hessian_matches_finite_differences():
    rng = np.random.default_rng(0)
    inst = random_instances(seed=2, m=5, count=1)[0]
    model = exact.kernel_inputs(inst.grasp).model
    S = np.zeros((layout.WORK_ROWS, 6))
    F = np.zeros((5, 3))
    T = np.zeros(5)
    S[layout.R_QR] = inst.wrench
    for _ in range(5):
        S[layout.R_L] = rng.normal(size=6)
        kern._evaluate(model, 0.0, S, layout.R_QR, layout.R_L, F, T, layout.R_G1, layout.R_H1, True)
        H = np.tril(S[layout.R_H1 : layout.R_H1 + 6])
        H = H + np.tril(H, -1).T
        l0, g0 = S[layout.R_L].copy(), S[layout.R_G1].copy()
        J = np.zeros((6, 6))
        for k in range(6):
            S[layout.R_L] = l0
            S[layout.R_L, k] += 1e-7
            kern._evaluate(
                model, 0.0, S, layout.R_QR, layout.R_L, F, T, layout.R_G2, layout.R_H2, True
            )
            J[:, k] = -(S[layout.R_G2] - g0) / 1e-7
        np.testing.assert_allclose(J, H, atol=1e-5)


@pytest.mark.parametrize(
    "kwargs, argument",
    [
        (dict(wrench=[1.0, 2.0]), "wrench"),
        (dict(wrench="force"), "wrench"),
        (dict(wrench=np.array([np.nan, 0, 0, 0, 0, 0])), "wrench"),
        (dict(wrench=np.array([np.inf, 0, 0, 0, 0, 0]), warm_start=np.zeros(6)), "wrench"),
        (dict(cone_shift=-0.1), "cone_shift"),
        (dict(cone_shift="x"), "cone_shift"),
        (dict(weights=[1.0, 1.0]), "weights"),
        (dict(weights=[1.0, -1.0, 1.0]), "weights"),
        (dict(warm_start=np.zeros(5)), "warm_start"),
        (dict(warm_start=np.array([0, 0, 0, 0, 0, np.nan])), "warm_start"),
        (dict(max_iterations=-1), "max_iterations"),
        (dict(max_iterations=2.5), "max_iterations"),
        (dict(tol=0.0), "tol"),
        (dict(grasp="not a grasp"), "grasp"),
    ],
)
@pytest.mark.parametrize("solver", ["optimal", "clarabel", "batch"])
def test_bad_input_names_the_argument(kwargs, argument, solver):
    args = dict(grasp=SEED_GRASPS[3], wrench=np.array([0.0, -1.0, 0, 0, 0, 0]))
    args.update(kwargs)
    if solver == "clarabel":
        unknown = {"warm_start", "max_iterations", "tol"} & set(kwargs)
        if unknown:
            # Clarabel has no such option: through the public API that is refused by name.
            from flrs_core import solve

            g, q = args.pop("grasp"), args.pop("wrench")
            with pytest.raises(FLRSInputError) as err:
                solve(g, q, method="clarabel", **args)
            assert err.value.argument in unknown | {"wrench", "grasp"}
            return
        fn = exact.solve_clarabel
    elif solver == "batch":
        argument = "wrenches" if argument == "wrench" else argument
        w = args.pop("wrench")
        args["wrenches"] = w if isinstance(w, str) else np.atleast_2d(w)
        fn = exact.solve_optimal_batch
    else:
        fn = exact.solve_optimal
    with pytest.raises(FLRSInputError) as err:
        fn(**args)
    assert err.value.argument == argument


def test_iteration_cap_falls_back_to_clarabel():
    inst = next(
        i
        for i in random_instances(seed=11, m=6, count=30)
        if exact.solve_optimal(i.grasp, i.wrench).converged
    )
    r = exact.solve_optimal(inst.grasp, inst.wrench, max_iterations=0)
    assert r.fallbacks == 1 and r.method == "clarabel"
    assert "answered by clarabel" in r.message
    assert r.converged
    np.testing.assert_allclose(
        r.forces, exact.solve_optimal(inst.grasp, inst.wrench).forces, atol=1e-6
    )


# ----------------------------------------------------------------------------------
# Nearly disengaged contacts: engagements s_i down to 1e-12 (weights up to 1e24).
# ----------------------------------------------------------------------------------
def _pyramid_feasible(grasp, Q, edges=8):
    """Independent feasibility check: scipy linprog on friction pyramids inscribed in the
    cones (shift 0).  True proves that admissible forces exist (for every engagement
    s_i > 0: without an apex shift the feasible set does not depend on s)."""
    from scipy.optimize import linprog

    cols = []
    W = grasp.grasp_matrix
    for i in range(grasp.m):
        if grasp.engagement[i] == 0.0:
            continue
        Wi = W[:, 3 * i : 3 * i + 3]
        if grasp.bidirectional[i]:
            cols += [Wi, -Wi]
            continue
        n, t1, t2 = grasp.frames[i][:, 0], grasp.frames[i][:, 1], grasp.frames[i][:, 2]
        mu = grasp.friction[i] * np.cos(np.pi / edges)
        th = 2 * np.pi * np.arange(edges) / edges
        E = n[:, None] + mu * (np.cos(th) * t1[:, None] + np.sin(th) * t2[:, None])
        cols.append(Wi @ E)
    A = np.hstack(cols)
    res = linprog(np.zeros(A.shape[1]), A_eq=A, b_eq=Q, bounds=(0, None), method="highs")
    return res.status == 0


def _check_valid(grasp, Q, r, shift=0.0):
    """CONVERGED: W F = Q and the (shifted) cones to 1e-9 of max(|F|, |Q|), recomputed
    here; INFEASIBLE: the certificate verified from the definition of the polar cone."""
    if r.status is Status.CONVERGED:
        # W F = Q measured in the grasp's own frame (issue #12: moments about the engaged
        # contacts' centroid, lengths in units of its size), the frame written afresh
        c, L = H.grasp_frame(grasp)
        c = np.array([float(x) for x in c])
        res = _wrench_of(grasp, r.forces) - Q
        res = np.concatenate([res[:3], (res[3:] - np.cross(c, res[:3])) / L])
        Qn = np.concatenate([Q[:3], (Q[3:] - np.cross(c, Q[:3])) / L])
        scale = max(np.linalg.norm(Qn), np.linalg.norm(r.forces))
        assert np.linalg.norm(res) <= 1e-9 * scale, r.message
        assert _cone_violation(grasp, r.forces, shift) <= 1e-9 * scale, r.message
        assert np.all(r.forces[grasp.engagement == 0.0] == 0.0)
    else:
        assert r.status is Status.INFEASIBLE, r.message
        _verify_certificate(grasp, Q, r.certificate, shift)


REPRO_Q = np.array([0.3, -0.5, 0.2, 0.1, -0.2, 0.3])


@pytest.mark.parametrize("s0", [1e-3, 1e-5, 1e-9, 1e-12])
def test_nearly_disengaged_contact_that_must_carry_load(s0):
    # Reviewer's reproducer (s0 = 1e-5): contact 0 is needed (contacts 1, 2 alone cannot
    # produce Q), so its force stays O(1) while its weight grows like 1/s0^2 and the
    # optimal dual like 1/s0^2.  This used to end FAILED (kernel and Clarabel).
    g = SEED_GRASPS[3].with_engagement([s0, 1, 1])
    r = exact.solve_optimal(g, REPRO_Q)
    assert r.status is Status.CONVERGED, r.message
    _check_valid(g, REPRO_Q, r)
    assert certify(g, REPRO_Q, r.forces)[0]
    rc = exact.solve_clarabel(g, REPRO_Q)
    assert rc.status is Status.CONVERGED, rc.message
    assert abs(r.force_norm - rc.force_norm) <= 1e-6 * rc.force_norm
    # the optimum is continuous in s0: close to the kernel's own answer at s0 = 1e-2
    ref = exact.solve_optimal(SEED_GRASPS[3].with_engagement([1e-2, 1, 1]), REPRO_Q)
    assert ref.method == "optimal" and abs(r.force_norm - ref.force_norm) <= 1e-4 * ref.force_norm
    assert np.linalg.norm(r.forces[0]) > 0.5  # contact 0 still carries its share
    for method in ("auto", "optimal"):
        ra = solve(g, REPRO_Q, method=method)
        assert ra.status is Status.CONVERGED, ra.message


def test_tiny_engagement_agrees_with_weights():
    # engagement s acts as the weight 1/s^2: the same problem both ways, and Clarabel's
    # scaled formulation answers both alike
    g = SEED_GRASPS[3]
    s0 = 1e-5
    r_s = exact.solve_optimal(g.with_engagement([s0, 1, 1]), REPRO_Q)
    r_w = exact.solve_optimal(g, REPRO_Q, weights=[1 / s0**2, 1, 1])
    assert r_s.status is Status.CONVERGED and r_w.status is Status.CONVERGED
    assert abs(r_s.force_norm - r_w.force_norm) <= 1e-6 * r_s.force_norm
    np.testing.assert_allclose(r_s.forces, r_w.forces, atol=1e-5)


S_SWEEP = (1e-12, 1e-9, 1e-6, 1e-3, 0.1)


@pytest.fixture(scope="module")
def sweep_instances():
    """Random grasps (m = 3..8) with their pyramid feasibility (independent of s)."""
    out = []
    for m in range(3, 9):
        for inst in random_instances(seed=23, m=m, count=10):
            out.append((inst, _pyramid_feasible(inst.grasp, inst.wrench)))
    return out


@pytest.mark.parametrize("s", S_SWEEP)
@pytest.mark.parametrize("pattern", ["one", "half"])
def test_engagement_sweep_never_fails(sweep_instances, s, pattern):
    counts = {Status.CONVERGED: 0, Status.INFEASIBLE: 0}
    for inst, feasible in sweep_instances:
        m = inst.grasp.m
        e = np.ones(m)
        if pattern == "one":
            e[0] = s
        else:
            e[::2] = s
        g = inst.grasp.with_engagement(e)
        r = exact.solve_optimal(g, inst.wrench)
        assert r.status in counts, (m, s, r.message)
        counts[r.status] += 1
        _check_valid(g, inst.wrench, r)
        if feasible:  # linprog proved admissible forces exist
            assert r.status is Status.CONVERGED, (m, s, r.message)
    assert counts[Status.CONVERGED] > 15 and counts[Status.INFEASIBLE] > 5, counts


@pytest.mark.parametrize("s", [1e-9, 1e-3])
def test_engagement_sweep_with_cone_shift(sweep_instances, s):
    c = exact.SEED_CONE_SHIFT
    for inst, _ in sweep_instances[::3]:
        e = np.ones(inst.grasp.m)
        e[0] = s
        g = inst.grasp.with_engagement(e)
        r = exact.solve_optimal(g, inst.wrench, cone_shift=c)
        _check_valid(g, inst.wrench, r, c)


def test_clarabel_is_well_scaled_for_tiny_engagements():
    # the reference itself (no kernel involved) answers the reproducer at every s0
    for s0 in (1e-3, 1e-6, 1e-9, 1e-12):
        g = SEED_GRASPS[3].with_engagement([s0, 1, 1])
        rc = exact.solve_clarabel(g, REPRO_Q)
        assert rc.status is Status.CONVERGED, (s0, rc.message)
        _check_valid(g, REPRO_Q, rc)


def _random_model_grasp(rng, m, trial):
    """A random grasp: graded and zero engagement, bi-directional contacts, and on every
    other trial force bounds and soft fingers (0 on the bi-directional contacts)."""
    P = rng.normal(size=(m, 3)) * 10.0 ** rng.uniform(-2, 2) + rng.normal(size=3) * 5.0
    N = rng.normal(size=(m, 3))
    mu = rng.uniform(0.1, 1.5, size=m)
    s = np.where(rng.random(m) < 0.2, 0.0, rng.uniform(0.3, 1.0, size=m))
    b = rng.random(m) < 0.2
    model = {}
    if trial % 2:
        model = dict(
            min_normal_force=np.where(b, 0.0, rng.uniform(0, 0.2, size=m)),
            max_normal_force=np.where(rng.random(m) < 0.3, np.inf, rng.uniform(2, 9, size=m)),
            torsional_friction=np.where(b, 0.0, rng.uniform(0, 0.05, size=m)),
        )
    return Grasp(P, N, mu, engagement=s, bidirectional=b, **model)


def test_new_grasp_set_up_equals_the_tables_call_bit_for_bit():
    """``kernel_inputs`` (one compiled call on the grasp's buffer, ``_grasp_kernel.
    exact_setup``, and views of its model) against ``_grasp_kernel.exact_tables`` on the
    grasp's arrays (the set-up it replaces): the same tables, model and rank, and the same
    answers from both pages, bit for bit."""
    from flrs_core.grasp import contact_model_arrays

    rng = np.random.default_rng(29)
    solve_page = pages.dual_newton()
    for trial in range(80):
        g = _random_model_grasp(rng, int(rng.integers(2, 11)), trial)
        geo, winv, pnull, basis, rank, model, pm, F, M, D, C, T = tables.exact_tables(
            g.positions,
            g.normals,
            g.friction,
            g.engagement,
            g.bidirectional,
            *contact_model_arrays(g),
            g.scale,
            pages.FIRST_PAGE_SLOTS,
        )
        data = exact.kernel_inputs(g)
        for got, want in (
            (data.model, model),
            (data.geo, geo),
            (data.winv, winv),
            (data.pnull, pnull),
            (data.range_basis, basis),
            (data.center, model[layout.O_CX : layout.O_CX + 3]),
        ):
            assert got.shape == want.shape
            np.testing.assert_array_equal(got, want)
            assert not got.flags.writeable or want is model  # (the model: the kernel's)
        assert data.rank_deficient == (rank < 6)
        assert data.length == model[layout.O_L] and data.soft == g.has_soft_contacts
        assert data.uses_model == (model[layout.O_EXT] > 0.0)
        assert data.bidirectional is g.bidirectional
        np.testing.assert_array_equal(data.page[0][len(model) :][:2], pm[len(model) :][:2])
        # the compiled page (exact_tables, exact_setup) is the Python one (pages.paged):
        # model, page header and zero torques (the other slots are written by each solve)
        py = pages.paged(model, pages.FIRST_PAGE_SLOTS)
        t = layout._page_layout(g.m, pages.FIRST_PAGE_SLOTS)[5]
        assert py.shape == pm.shape
        np.testing.assert_array_equal(py[: len(model) + 2], pm[: len(model) + 2])
        np.testing.assert_array_equal(py[t:], pm[t:])
        for _ in range(3):
            Q = rng.normal(size=6) * rng.uniform(0.1, 10.0)
            r = exact.solve_optimal(g, Q)
            code, it, res, k = solve_page(pm, Q, exact._COLD, 0.0, exact.MAX_ITERATIONS, 1e-12)
            if r.method != "optimal" or r.dual is None:
                continue  # (Clarabel or the uniform-weight certificate answered)
            assert r.iterations == it and (r.residual == res or math.isnan(res))
            np.testing.assert_array_equal(r.forces, F[k])
            np.testing.assert_array_equal(r.friction_margin, M[k])
            np.testing.assert_array_equal(r.dual, D[k])
            if g.has_soft_contacts:
                np.testing.assert_array_equal(r.torques, T[k])
            assert not r.forces.flags.writeable and not r.dual.flags.writeable


def test_solve_optimal_errors_name_the_argument_in_the_same_order():
    """The first bad argument is named, in the order wrench, cone_shift, weights,
    warm_start, max_iterations / tol, whichever path (new grasp or prepared) it takes."""
    g = SEED_GRASPS[4]
    Q = np.array([0.0, -1.0, 0, 0, 0, 0])
    cases = [
        (dict(wrench=[1, 2]), "wrench"),
        (dict(wrench=np.array([np.nan, 0, 0, 0, 0, 0]), cone_shift=-1.0), "cone_shift"),
        (dict(cone_shift=-1.0, weights=[1, 1]), "cone_shift"),
        (dict(weights=[1, 1], warm_start=[1.0]), "weights"),
        (dict(warm_start=[1.0], max_iterations=-1), "warm_start"),
        (dict(max_iterations=-1), "max_iterations"),
        (dict(tol=1.0), "tol"),
        (dict(wrench=np.array([np.nan, 0, 0, 0, 0, 0])), "wrench"),
        (dict(warm_start=np.array([np.inf, 0, 0, 0, 0, 0])), "warm_start"),
    ]
    for fresh in (False, True):
        for kw, argument in cases:
            kw = dict(kw)
            wrench = kw.pop("wrench", Q)
            grasp = Grasp(g.positions, g.normals, g.friction) if fresh else g
            with pytest.raises(FLRSInputError) as info:
                exact.solve_optimal(grasp, wrench, **kw)
            assert info.value.argument == argument, (kw, info.value)
