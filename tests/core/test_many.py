"""solve_many against the user's own loop of solve(Grasp(...), ...), row for row, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

import flrs_core
from flrs_core import FLRSInputError, Grasp, solve, solve_many
from flrs_core.random_grasps import random_instances


def _dataset(k, m, seed, one_sided_fraction=0.3):
    inst = random_instances(seed, m, k, one_sided_fraction=one_sided_fraction)
    P = np.array([x.grasp.positions for x in inst])
    N = np.array([x.grasp.normals for x in inst])
    mu = np.array([x.grasp.friction for x in inst])
    Q = np.array([x.wrench for x in inst])
    return P, N, mu, Q


MODEL = ("min_normal_force", "max_normal_force", "torsional_friction")


def _looped(P, N, mu, Q, method="optimal", engagement=None, bidirectional=None, **options):
    """The reference: one Grasp per grasp, one solve per wrench, results stacked."""
    k, m = P.shape[:2]
    model = {f: np.broadcast_to(options.pop(f), (k, m)) for f in MODEL if f in options}
    s = np.ones((k, m)) if engagement is None else np.broadcast_to(engagement, (k, m))
    b = np.zeros((k, m), bool) if bidirectional is None else np.broadcast_to(bidirectional, (k, m))
    mu = np.broadcast_to(mu, (k, m))
    Q3 = Q[:, None, :] if Q.ndim == 2 else Q
    weights = options.pop("weights", None)
    rows = []
    for i in range(k):
        g = Grasp(
            P[i],
            N[i],
            np.array(mu[i]),
            engagement=np.array(s[i]),
            bidirectional=np.array(b[i]),
            **{f: np.array(a[i]) for f, a in model.items()},
        )
        opts = dict(options)
        if weights is not None:
            opts["weights"] = np.array(np.broadcast_to(weights, (k, m))[i])
        rows.append([solve(g, Q3[i, j], method=method, **opts) for j in range(Q3.shape[1])])
    return rows


def _assert_same(many, rows, squeeze):
    for i, row in enumerate(rows):
        for j, r in enumerate(row):
            at = (i,) if squeeze else (i, j)
            where = f"grasp {i} wrench {j}"
            assert many.status[at] == r.status.value, where
            assert many.method[at] == r.method, where
            assert many.iterations[at] == r.iterations, where
            np.testing.assert_array_equal(many.forces[at], r.forces, err_msg=where)
            np.testing.assert_array_equal(many.margins[at], r.friction_margin, err_msg=where)
            np.testing.assert_array_equal(many.residual[at], r.residual, err_msg=where)
            np.testing.assert_array_equal(many.torques[at], r.torques, err_msg=where)
            np.testing.assert_array_equal(many.capacity[at], r.capacity, err_msg=where)
            assert many.converged[at] == (r.status is flrs_core.Status.CONVERGED)


@pytest.mark.parametrize("m", [3, 4, 7])
def test_optimal_matches_looped_solve(m):
    P, N, mu, Q = _dataset(120, m, seed=11)
    many = solve_many(P, N, mu, Q)
    assert many.forces.shape == (120, m, 3) and many.status.shape == (120,)
    _assert_same(many, _looped(P, N, mu, Q), squeeze=True)
    # the random set has infeasible rows (one-sided grasps): both kinds are compared
    assert {"converged", "infeasible"} <= set(many.status.tolist())


def test_optimal_many_wrenches_per_grasp_and_one_wrench_for_all():
    P, N, mu, _ = _dataset(40, 4, seed=3)
    rng = np.random.default_rng(5)
    Q = rng.uniform(-1, 1, size=(40, 16, 6))
    many = solve_many(P, N, mu, Q)
    assert many.forces.shape == (40, 16, 4, 3) and many.status.shape == (40, 16)
    _assert_same(many, _looped(P, N, mu, Q), squeeze=False)
    one = solve_many(P, N, mu, Q[0, 0])
    _assert_same(one, _looped(P, N, mu, np.broadcast_to(Q[0, 0], (40, 6))), squeeze=True)


def test_optimal_padded_contacts_weights_shift_and_bidirectional():
    P, N, mu, Q = _dataset(60, 6, seed=8)
    s = np.ones((60, 6))
    s[::2, 4:] = 0.0  # every other grasp is a 4-contact grasp padded to 6
    s[1::3, 0] = 0.3
    b = np.zeros((60, 6), bool)
    b[::5, 1] = True
    w = np.linspace(0.5, 2.0, 6)  # broadcast to every grasp
    opts = dict(cone_shift=0.05, weights=w)
    many = solve_many(P, N, mu, Q, engagement=s, bidirectional=b, **opts)
    _assert_same(many, _looped(P, N, mu, Q, engagement=s, bidirectional=b, **opts), True)
    padded = many.forces[::2, 4:]
    assert np.all(padded == 0.0)


def test_rows_the_kernel_cannot_finish_go_through_solve():
    # one Newton iteration: most rows do not converge and the single path hands them to
    # Clarabel; solve_many must give exactly those answers
    P, N, mu, Q = _dataset(30, 4, seed=2, one_sided_fraction=0.0)
    many = solve_many(P, N, mu, Q, max_iterations=1)
    assert "clarabel" in set(many.method.tolist())
    _assert_same(many, _looped(P, N, mu, Q, max_iterations=1), squeeze=True)


def test_workers_do_not_change_the_results():
    P, N, mu, Q = _dataset(1200, 4, seed=21)
    one = solve_many(P, N, mu, Q, workers=1)
    for workers in (2, 3):  # 4 blocks: on 3 threads, one thread takes a second block
        other = solve_many(P, N, mu, Q, workers=workers)
        for a, b in zip(one, other):
            np.testing.assert_array_equal(a, b)
    assert not one.forces.flags.writeable


def test_a_failing_block_raises_and_drops_the_blocks_not_started():
    import time

    from flrs_core.many import _run

    ran = []

    def kernel(lo, hi, tag):
        ran.append(lo)
        if lo == 0:
            raise RuntimeError(f"block {lo}-{hi} failed ({tag})")
        time.sleep(0.01)

    with pytest.raises(RuntimeError, match=r"block 0-\d+ failed \(x\)"):
        _run(kernel, 100_000, 2, "x")  # 32 blocks on 2 threads
    assert 1 <= len(ran) < 32


@pytest.mark.parametrize("k", [0, 1, 255, 256, 1200, 100_000])
@pytest.mark.parametrize("workers", [1, 2, 7])
def test_blocks_cover_every_grasp_once_in_order(k, workers):
    from flrs_core.many import BLOCKS_PER_WORKER, MIN_BLOCK, _blocks

    blocks = _blocks(k, workers)
    assert blocks[0][0] == 0 and blocks[-1][1] == k
    assert all(a[1] == b[0] for a, b in zip(blocks, blocks[1:]))
    if workers == 1:
        assert len(blocks) == 1
    else:  # several blocks per thread where the grasps allow, none below MIN_BLOCK
        assert len(blocks) == max(1, min(workers * BLOCKS_PER_WORKER, k // MIN_BLOCK))
        assert len(blocks) == 1 or min(hi - lo for lo, hi in blocks) >= MIN_BLOCK


def test_friction_broadcasts():
    P, N, _, Q = _dataset(20, 4, seed=4)
    a = solve_many(P, N, 0.5, Q)
    b = solve_many(P, N, np.full((20, 4), 0.5), Q)
    c = solve_many(P, N, np.full((20, 1), 0.5), Q)
    for x, y, z in zip(a, b, c):
        np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(x, z)
    _assert_same(a, _looped(P, N, np.full((20, 4), 0.5), Q), squeeze=True)


def test_bad_inputs_name_the_row():
    P, N, mu, Q = _dataset(10, 4, seed=1)
    P2 = P.copy()
    P2[7, 2, 1] = np.nan
    with pytest.raises(
        FLRSInputError, match=r"positions: grasp 7, contact 2: must be finite, got nan$"
    ):
        solve_many(P2, N, mu, Q)
    P3 = P.copy()
    P3[4, 1] = P3[4, 0]  # coincident contacts: Grasp's own check, named by row
    with pytest.raises(FLRSInputError, match=r"grasp 4: .*coincide"):
        solve_many(P3, N, mu, Q)
    Q2 = Q.copy()
    Q2[3, 5] = np.inf
    with pytest.raises(FLRSInputError, match=r"wrenches: grasp 3: must be finite"):
        solve_many(P, N, mu, Q2)
    with pytest.raises(FLRSInputError, match="friction"):
        solve_many(P, N, np.ones(3), Q)
    with pytest.raises(FLRSInputError, match="wrenches"):
        solve_many(P, N, mu, np.zeros((10, 5)))
    with pytest.raises(FLRSInputError, match="method"):
        solve_many(P, N, mu, Q, method="nope")
    with pytest.raises(FLRSInputError, match="warm_start"):
        solve_many(P, N, mu, Q, warm_start=np.zeros(6))


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize(
    "name, at", [("positions", (6, 1, 2)), ("normals", (2, 3, 0)), ("friction", (9, 1))]
)
def test_a_non_finite_entry_is_named_wherever_it_is(name, at, value):
    # the finiteness checks read an array's smallest and largest entries first: a NaN
    # or an infinity of either sign must still be found and named, at any place
    P, N, mu, Q = _dataset(10, 4, seed=1)
    arrays = {"positions": P, "normals": N, "friction": mu}
    arrays[name] = arrays[name].copy()
    arrays[name][at] = value
    where = f"grasp {at[0]}, contact {at[1]}"
    with pytest.raises(FLRSInputError, match=rf"^{name}: {where}: must be finite, got"):
        solve_many(arrays["positions"], arrays["normals"], arrays["friction"], Q)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf, 2e50, -2e50])
@pytest.mark.parametrize("shape", ["(6,)", "(k, 6)", "(k, n, 6)"])
def test_a_bad_wrench_is_named_in_every_shape(shape, value):
    P, N, mu, Q = _dataset(10, 4, seed=1)
    Q, at, where = {
        "(6,)": (Q[0].copy(), (4,), "grasp 0"),
        "(k, 6)": (Q.copy(), (5, 4), "grasp 5"),
        "(k, n, 6)": (np.stack([Q, Q], axis=1), (5, 1, 4), "grasp 5, wrench 1"),
    }[shape]
    Q[at] = value
    with pytest.raises(FLRSInputError, match=rf"^wrenches: {where}: must be finite"):
        solve_many(P, N, mu, Q)


def test_inputs_in_any_memory_layout_give_the_same_rows():
    # Fortran-ordered, strided and negatively strided inputs: copied into the compiled
    # loop's C layout
    P, N, mu, Q = _dataset(40, 4, seed=6)
    ref = solve_many(P, N, mu, Q)
    wide = np.zeros((40, 12))
    wide[:, ::2] = Q  # a strided view of every other column

    def backwards(a):  # the same values, read through negative strides
        return np.ascontiguousarray(a[::-1])[::-1]

    for args in (
        (np.asfortranarray(P), np.asfortranarray(N), np.asfortranarray(mu), np.asfortranarray(Q)),
        (P, N, mu, wide[:, ::2]),
        (backwards(P), backwards(N), backwards(mu), backwards(Q)),
    ):
        other = solve_many(*args)
        for a, b in zip(ref, other):
            np.testing.assert_array_equal(a, b)


def test_flrs_matches_looped_solve():
    P, N, mu, _ = _dataset(30, 4, seed=6)
    rng = np.random.default_rng(9)
    Q = rng.uniform(-1, 1, size=(30, 3, 6))
    s = np.ones((30, 4))
    s[::3, 3] = 0.0
    many = solve_many(P, N, mu, Q, method="flrs", engagement=s, convergence_offset=0.02)
    _assert_same(
        many,
        _looped(P, N, mu, Q, method="flrs", engagement=s, convergence_offset=0.02),
        squeeze=False,
    )
    assert "converged" in set(many.status.ravel().tolist())


def test_no_kernel_compiles_after_warmup():
    flrs_core.warmup()
    before = flrs_core.kernel_counts()[0]
    P, N, mu, Q = _dataset(20, 5, seed=12, one_sided_fraction=0.6)
    ro = P.copy()
    ro.setflags(write=False)
    solve_many(
        ro,
        N.astype(np.float32),
        mu[:, :1],
        Q[0],
        engagement=np.ones(5),
        cone_shift=0.05,
        weights=np.ones(5),
    )
    solve_many(P, N, 0.5, np.ones((20, 2, 6)), bidirectional=np.zeros(5, bool), workers=2)
    assert flrs_core.kernel_counts()[0] == before


def _statuses(many):
    return set(np.asarray(many.status).ravel().tolist())


def test_optimal_force_bounds_match_looped_solve():
    # per-contact minimum (k, m), a ceiling for every grasp (m,) with an inf in it: rows
    # that the minimum makes infeasible and rows the ceiling limits are both compared
    P, N, mu, Q = _dataset(80, 4, seed=31)
    rng = np.random.default_rng(2)
    lo = rng.uniform(0.0, 0.3, size=(80, 4))
    hi = np.array([2.0, np.inf, 1.5, 3.0])
    many = solve_many(P, N, mu, Q, min_normal_force=lo, max_normal_force=hi)
    _assert_same(many, _looped(P, N, mu, Q, min_normal_force=lo, max_normal_force=hi), True)
    assert {"converged", "infeasible"} <= _statuses(many)
    # the bounds hold where the row converged (normal force = f . n)
    fn = np.einsum("kmi,kmi->km", many.forces, N / np.linalg.norm(N, axis=2, keepdims=True))
    ok = many.converged
    assert np.all(fn[ok] >= lo[ok] - 1e-9) and np.all(
        fn[ok] <= np.broadcast_to(hi, fn.shape)[ok] + 1e-9
    )
    assert np.all(many.torques == 0.0)


def test_optimal_soft_fingers_match_looped_solve_with_torques():
    P, N, mu, _ = _dataset(50, 4, seed=17, one_sided_fraction=0.2)
    rng = np.random.default_rng(4)
    Q = rng.uniform(-1, 1, size=(50, 3, 6))
    gamma = np.where(rng.uniform(size=(50, 4)) < 0.6, rng.uniform(0.01, 0.2, (50, 4)), 0.0)
    opts = dict(torsional_friction=gamma, max_normal_force=4.0, cone_shift=0.02)
    many = solve_many(P, N, mu, Q, **opts)
    _assert_same(many, _looped(P, N, mu, Q, **opts), squeeze=False)
    assert np.any(many.torques != 0.0) and "converged" in _statuses(many)
    # |tau_i| <= gamma_i f_n,i on converged rows
    U = N / np.linalg.norm(N, axis=2, keepdims=True)
    fn = np.einsum("kjmi,kmi->kjm", many.forces, U)
    ok = many.converged[..., None] & np.ones(fn.shape, bool)
    assert np.all(np.abs(many.torques)[ok] <= (gamma[:, None, :] * fn)[ok] + 1e-9)


def test_model_with_weights_padding_and_bidirectional():
    P, N, mu, Q = _dataset(40, 5, seed=23)
    s = np.ones((40, 5))
    s[::2, 4] = 0.0
    b = np.zeros((40, 5), bool)
    b[1::4, 2] = True
    lo = np.where(b, 0.0, 0.05)  # a bi-directional contact takes no minimum
    gamma = np.where(b, 0.0, 0.03)
    opts = dict(
        min_normal_force=lo,
        max_normal_force=5.0,
        torsional_friction=gamma,
        weights=np.linspace(1.0, 2.0, 5),
    )
    many = solve_many(P, N, mu, Q, engagement=s, bidirectional=b, **opts)
    _assert_same(many, _looped(P, N, mu, Q, engagement=s, bidirectional=b, **opts), True)
    assert np.all(many.forces[::2, 4] == 0.0)


def _mixed_block(k=48, m=5, seed=41):
    """k grasps of m contacts that take the branches of the per-grasp tables, mixed: full
    rank, collinear contacts (rank 5: the SVD and a null-space projector), two engaged
    contacts (rank 5, the rest padded by engagement 0), one engaged contact (the full
    SVD), engagement below 1 (non-unit weights: the rank test's own Gram matrix), a
    bi-directional contact, force bounds on some grasps and soft fingers on others."""
    P, N, mu, Q = _dataset(k, m, seed=seed)
    rng = np.random.default_rng(seed)
    s = np.ones((k, m))
    b = np.zeros((k, m), bool)
    lo = np.zeros((k, m))
    hi = np.full((k, m), np.inf)
    gamma = np.zeros((k, m))
    for i in range(k):
        kind = i % 7
        if kind == 1:  # collinear contacts on the x axis, normals across it
            P[i] = np.c_[np.linspace(-1.0, 1.0, m), np.zeros(m), np.zeros(m)]
            N[i] = np.c_[np.zeros(m), np.cos(np.arange(m)), np.sin(np.arange(m))]
        elif kind == 2:
            s[i, 2:] = 0.0
        elif kind == 3:
            s[i] = rng.uniform(0.2, 1.0, m)
            b[i, 0] = True
        elif kind == 4:
            lo[i] = 0.05
            hi[i] = 4.0
        elif kind == 5:
            gamma[i] = 0.05
        elif kind == 6:
            s[i, 1:] = 0.0
    opts = dict(
        engagement=s, bidirectional=b, min_normal_force=lo, max_normal_force=hi,
        torsional_friction=gamma,
    )  # fmt: skip
    return P, N, mu, Q, opts


@pytest.mark.parametrize("method", ["optimal", "flrs"])
def test_a_row_does_not_depend_on_the_grasps_before_it(method):
    # solve_many reuses one set of table arrays for the grasps of a block: a row must come
    # out bit for bit the same whichever grasps the block solved before it (here: the
    # block in reverse order, and the row alone), and equal to the single path's
    P, N, mu, Q, opts = _mixed_block()
    if method == "flrs":  # (FLRS refuses soft fingers)
        opts["torsional_friction"] = np.zeros_like(opts["torsional_friction"])
    else:  # per-grasp norm weights: the reweighted model on top of the tables
        opts["weights"] = np.random.default_rng(3).uniform(0.5, 2.0, P.shape[:2])
    k = P.shape[0]
    fwd = solve_many(P, N, mu, Q, method=method, workers=1, **opts)
    rev = np.arange(k)[::-1]
    back = solve_many(
        P[rev], N[rev], mu[rev], Q[rev], method=method, workers=1,
        **{f: (a[rev] if np.ndim(a) == 2 else a) for f, a in opts.items()},
    )  # fmt: skip
    for a, c in zip(fwd, back):
        np.testing.assert_array_equal(a, c[rev])
    for i in (0, 7, k - 1):
        alone = solve_many(
            P[i : i + 1], N[i : i + 1], mu[i : i + 1], Q[i : i + 1], method=method,
            **{f: a[i : i + 1] for f, a in opts.items()},
        )  # fmt: skip
        for a, c in zip(fwd, alone):
            np.testing.assert_array_equal(a[i], c[0])
    looped = _looped(P, N, mu, Q, method=method, **opts)
    _assert_same(fwd, looped, squeeze=True)
    if method == "optimal":  # both kinds of answer, and soft fingers' torques, came out
        assert {"converged", "infeasible"} <= _statuses(fwd)
        assert np.any(fwd.torques != 0.0)


def test_capacity_matches_solve_with_capacity():
    P, N, mu, Q = _dataset(12, 4, seed=5)
    opts = dict(max_normal_force=np.array([1.0, 2.0, 1.5, 2.5]), torsional_friction=0.05)
    many = solve_many(P, N, mu, Q, capacity=True, **opts)
    _assert_same(many, _looped(P, N, mu, Q, capacity=True, **opts), squeeze=True)
    assert np.all(np.isfinite(many.capacity) | np.isinf(many.capacity))
    assert np.all(np.isnan(solve_many(P, N, mu, Q, **opts).capacity))


def test_model_broadcasts_as_numpy_does():
    P, N, mu, Q = _dataset(15, 4, seed=9)
    a = solve_many(P, N, mu, Q, max_normal_force=3.0, torsional_friction=[0.0, 0.1, 0.0, 0.1])
    b = solve_many(
        P,
        N,
        mu,
        Q,
        max_normal_force=np.full((15, 1), 3.0),
        torsional_friction=np.tile([0.0, 0.1, 0.0, 0.1], (15, 1)),
    )
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def test_flrs_with_force_bounds_matches_and_refuses_soft_fingers():
    P, N, mu, Q = _dataset(20, 4, seed=13)
    opts = dict(max_normal_force=3.0, convergence_offset=0.02)
    many = solve_many(P, N, mu, Q, method="flrs", **opts)
    _assert_same(many, _looped(P, N, mu, Q, method="flrs", **opts), squeeze=True)
    with pytest.raises(FLRSInputError, match="torsional_friction"):
        solve_many(P, N, mu, Q, method="flrs", torsional_friction=0.1)


def test_bad_model_inputs_name_grasp_and_contact():
    P, N, mu, Q = _dataset(10, 4, seed=1)
    lo = np.zeros((10, 4))
    lo[6, 3] = -1.0
    with pytest.raises(FLRSInputError, match=r"min_normal_force: grasp 6, contact 3: .*got -1.0$"):
        solve_many(P, N, mu, Q, min_normal_force=lo)
    hi = np.full((10, 4), np.inf)
    hi[2, 1] = np.nan
    with pytest.raises(FLRSInputError, match=r"max_normal_force: grasp 2, contact 1: .*nan"):
        solve_many(P, N, mu, Q, max_normal_force=hi)
    with pytest.raises(FLRSInputError, match=r"torsional_friction: grasp 0, contact 0: .*inf"):
        solve_many(P, N, mu, Q, torsional_friction=np.inf)
    hi[2, 1] = 0.5
    lo[6, 3] = 0.0
    lo[2, 1] = 1.0
    with pytest.raises(FLRSInputError, match=r"min_normal_force: grasp 2, contact 1: minimum 1.0"):
        solve_many(P, N, mu, Q, min_normal_force=lo, max_normal_force=hi)
    b = np.zeros((10, 4), bool)
    b[8, 2] = True
    with pytest.raises(FLRSInputError, match=r"torsional_friction: grasp 8, contact 2: .*bi-dir"):
        solve_many(P, N, mu, Q, bidirectional=b, torsional_friction=0.1)
    with pytest.raises(FLRSInputError, match="capacity"):
        solve_many(P, N, mu, Q, capacity="yes")
    with pytest.raises(FLRSInputError, match="cone_shift"):  # above a ceiling: Grasp's path
        solve_many(P, N, mu, Q, max_normal_force=0.01, cone_shift=1.0)
