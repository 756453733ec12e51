"""The contact model of issue 14: normal force bounds, soft fingers, torques, capacity.

Grasp fields and their checks, pickling and the grasp frame; results (torques, margins,
certify); the Clarabel solver of the full model against an independent formulation;
wrench_capacity against Clarabel's direct capacity problem.
"""

import pickle

import numpy as np
import pytest

from flrs_core import FLRSInputError, Grasp

FOUR = dict(
    positions=np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0]]),
    normals=np.array([[-1.0, 0, 0], [1.0, 0, 0], [0, -1.0, 0], [0, 1.0, 0]]),
)
MODEL_FIELDS = ("min_normal_force", "max_normal_force", "torsional_friction")


# ----------------------------------------------------------------------------------
# Grasp fields
# ----------------------------------------------------------------------------------
def test_defaults_are_todays_model_and_read_only():
    g = Grasp(**FOUR)
    np.testing.assert_array_equal(g.min_normal_force, np.zeros(4))
    np.testing.assert_array_equal(g.max_normal_force, np.full(4, np.inf))
    np.testing.assert_array_equal(g.torsional_friction, np.zeros(4))
    assert not g.has_force_bounds and not g.has_soft_contacts
    assert g.model_options() == {}
    for name in MODEL_FIELDS:
        a = getattr(g, name)
        assert a.dtype == np.float64 and a.shape == (4,)
        with pytest.raises(ValueError):
            a[0] = 1.0
        with pytest.raises(ValueError):
            a.setflags(write=True)  # (shared defaults: nobody may make them writable)


@pytest.mark.parametrize("as_lists", [False, True])
def test_scalar_and_per_contact_values_are_stored_as_arrays(as_lists):
    P, N = FOUR["positions"], FOUR["normals"]
    if as_lists:  # the checked construction path (not the compiled accept pass)
        P, N = P.tolist(), N.tolist()
    g = Grasp(
        P, N, 0.5, min_normal_force=0.5, max_normal_force=[3, 4, np.inf, 5], torsional_friction=0.01
    )
    np.testing.assert_array_equal(g.min_normal_force, np.full(4, 0.5))
    np.testing.assert_array_equal(g.max_normal_force, [3, 4, np.inf, 5])
    np.testing.assert_array_equal(g.torsional_friction, np.full(4, 0.01))
    assert g.has_force_bounds and g.has_soft_contacts
    assert not g.max_normal_force.flags.writeable
    h = Grasp(**FOUR, max_normal_force=np.inf)  # explicit defaults: still today's model
    assert not h.has_force_bounds and not h.has_soft_contacts


def test_inputs_are_copied():
    hi = np.array([1.0, 2.0, 3.0, 4.0])
    g = Grasp(**FOUR, max_normal_force=hi)
    hi[0] = 100.0
    assert g.max_normal_force[0] == 1.0


BAD = [
    ("min_normal_force", [0, -1.0, 0, 0], "contact 1"),
    ("min_normal_force", [0, 0, np.nan, 0], "contact 2"),
    ("min_normal_force", [0, 0, 0, np.inf], "contact 3"),
    ("min_normal_force", -0.5, "contact 0"),
    ("max_normal_force", [1, 1, -2.0, 1], "contact 2"),
    ("max_normal_force", [1, np.nan, 1, 1], "contact 1"),
    ("max_normal_force", -np.inf, "contact 0"),
    ("max_normal_force", [1, 1, 1, 1e60], "contact 3"),
    ("torsional_friction", [0, 0, 0, -0.01], "contact 3"),
    ("torsional_friction", [np.nan, 0, 0, 0], "contact 0"),
    ("torsional_friction", np.inf, "contact 0"),
    ("max_normal_force", [1, 2], "shape (4,)"),
    ("torsional_friction", "soft", "string"),
    ("min_normal_force", [True, False, True, False], "booleans"),
]


@pytest.mark.parametrize("field,value,says", BAD)
@pytest.mark.parametrize("as_lists", [False, True])
def test_bad_values_name_the_field_and_contact(field, value, says, as_lists):
    P, N = FOUR["positions"], FOUR["normals"]
    if as_lists:
        P, N = P.tolist(), N.tolist()
    with pytest.raises(FLRSInputError) as e:
        Grasp(P, N, **{field: value})
    assert e.value.argument == field
    assert field in str(e.value) and says in str(e.value)


def test_minimum_above_maximum_names_the_contact():
    with pytest.raises(FLRSInputError, match=r"min_normal_force.*contact 2.*above"):
        Grasp(**FOUR, min_normal_force=[1, 1, 3, 1], max_normal_force=[2, 2, 2, 2])
    g = Grasp(**FOUR, min_normal_force=2.0, max_normal_force=2.0)  # equal is allowed
    assert g.has_force_bounds


def test_bidirectional_contacts_take_no_minimum_and_no_torsion():
    b = np.array([False, True, False, False])
    with pytest.raises(FLRSInputError, match=r"min_normal_force.*contact 1.*bi-directional"):
        Grasp(**FOUR, bidirectional=b, min_normal_force=1.0)
    with pytest.raises(FLRSInputError, match=r"torsional_friction.*contact 1.*bi-directional"):
        Grasp(**FOUR, bidirectional=b, torsional_friction=[0.1, 0.1, 0, 0])
    g = Grasp(
        **FOUR,
        bidirectional=b,
        min_normal_force=[1, 0, 1, 1],
        max_normal_force=[5, 3, 5, 5],
        torsional_friction=[0.1, 0, 0, 0.1],
    )
    assert g.max_normal_force[1] == 3.0  # (it bounds the force magnitude there)


def test_pickle_with_engagement_and_repr_carry_the_model():
    g = Grasp(
        **FOUR,
        min_normal_force=[0.1, 0.2, 0.3, 0.4],
        max_normal_force=[1, 2, np.inf, 4],
        torsional_friction=[0.01, 0, 0.02, 0],
    )
    for h in (pickle.loads(pickle.dumps(g)), g.with_engagement([1, 0.5, 1, 1])):
        for name in MODEL_FIELDS:
            np.testing.assert_array_equal(getattr(h, name), getattr(g, name))
            assert not getattr(h, name).flags.writeable
        assert h.has_force_bounds and h.has_soft_contacts
    text = repr(g)
    assert "max_normal_force=[ 1.  2. inf  4.]" in text and "torsional_friction" in text
    assert "torsional_friction" not in repr(Grasp(**FOUR))
    d = pickle.loads(pickle.dumps(Grasp(**FOUR)))
    assert not d.has_force_bounds and np.all(d.max_normal_force == np.inf)
    rebuilt = Grasp(g.positions, g.normals, g.friction, **g.model_options())
    np.testing.assert_array_equal(rebuilt.torsional_friction, g.torsional_friction)


def test_old_pickles_without_the_model_still_load():
    from flrs_core.grasp import _restore_grasp

    g = Grasp(**FOUR)
    old = _restore_grasp(g.positions, g.normals, g.friction, g.engagement, g.bidirectional, g.scale)
    assert not old.has_force_bounds and np.all(old.torsional_friction == 0.0)


def test_grasp_frame_measures_torsional_friction_in_its_length():
    gamma = np.array([0.01, 0.02, 0.0, 0.04])
    for scale in (1.0, 1e3, 1e-3):
        g = Grasp(
            FOUR["positions"] * scale + 7.0, FOUR["normals"], torsional_friction=gamma * scale
        )
        fr = g.frame
        # a length: divided by the frame's unit L (a power of two: exactly)
        np.testing.assert_array_equal(fr.torsional_friction, gamma * scale / fr.length)
        # the same grasp scaled: the same numbers relative to the grasp's size
        np.testing.assert_allclose(fr.torsional_friction * fr.length / fr.size, gamma, rtol=1e-11)
        assert not fr.torsional_friction.flags.writeable


# ----------------------------------------------------------------------------------
# An independent formulation: Clarabel in per-contact coordinates of the test's own
# tangent bases, object frame, all six wrench rows, torques in N m.
# ----------------------------------------------------------------------------------
def _basis(n):
    a = np.cross(n, [0.3, -0.5, 0.8] if abs(n[2]) < 0.9 else [1.0, 0.2, 0.1])
    a /= np.linalg.norm(a)
    return np.column_stack([n, a, np.cross(n, a)])  # f = T @ (fn, fa, fb)


def _direct_data(g):
    """Per contact variables (fn, fa, fb, tau): the wrench map (6, 4m), inequality rows
    (A, b, cones) and the objective diagonal (torque weight 1/gamma^2; a point contact's
    tau is fixed to 0 by two rows)."""
    import clarabel

    m = g.m
    Wm = np.zeros((6, 4 * m))
    rows, rhs, nonneg = [], [], 0
    socs = []
    diag = np.ones(4 * m)
    for i in range(m):
        T = _basis(g.normals[i])
        p = g.positions[i]
        for k in range(3):
            Wm[:3, 4 * i + k] = T[:, k]
            Wm[3:, 4 * i + k] = np.cross(p, T[:, k])
        Wm[3:, 4 * i + 3] = g.normals[i]
        gam = g.torsional_friction[i]
        diag[4 * i + 3] = 1.0 / gam**2 if gam > 0 else 1.0

        def row(coefs, b):
            r = np.zeros(4 * m)
            for k, x in coefs:
                r[4 * i + k] = x
            rows.append(r)
            rhs.append(b)

        row([(3, 1.0), (0, -gam)], 0.0)  # tau <= gamma fn
        row([(3, -1.0), (0, -gam)], 0.0)  # -tau <= gamma fn
        row([(0, -1.0)], -g.min_normal_force[i])
        nonneg += 3
        if np.isfinite(g.max_normal_force[i]):
            row([(0, 1.0)], g.max_normal_force[i])
            nonneg += 1
    for i in range(m):
        blk = np.zeros((3, 4 * m))
        blk[0, 4 * i] = -g.friction[i]
        blk[1, 4 * i + 1] = -1.0
        blk[2, 4 * i + 2] = -1.0
        socs.append(blk)
    G = np.vstack(rows + socs)
    h = np.concatenate([rhs, np.zeros(3 * m)])
    cones = [clarabel.NonnegativeConeT(nonneg)] + [clarabel.SecondOrderConeT(3)] * m
    return Wm, G, h, cones, diag


def _settings():
    import clarabel

    s = clarabel.DefaultSettings()
    s.verbose = False
    for name in ("tol_feas", "tol_gap_abs", "tol_gap_rel"):
        setattr(s, name, 1e-11)
    return s


def direct_min_norm(g, Q):
    """(status, forces (m, 3), torques (m,)) of the model's minimum-norm problem."""
    import clarabel
    import scipy.sparse as sp

    Wm, G, h, cones, diag = _direct_data(g)
    import clarabel as cl

    A = sp.csc_matrix(np.vstack([Wm, G]))
    b = np.concatenate([Q, h])
    sol = clarabel.DefaultSolver(
        sp.diags(diag, format="csc"),
        np.zeros(4 * g.m),
        A,
        b,
        [cl.ZeroConeT(6)] + cones,
        _settings(),
    ).solve()
    x = np.asarray(sol.x).reshape(g.m, 4)
    F = np.array([_basis(g.normals[i]) @ x[i, :3] for i in range(g.m)])
    return str(sol.status), F, x[:, 3]


def direct_capacity(g, Q):
    """max t s.t. W F + T tau = t Q, (F, tau) admissible, t >= 0, by Clarabel directly."""
    import clarabel
    import scipy.sparse as sp

    Wm, G, h, cones, _ = _direct_data(g)
    n = 4 * g.m + 1
    Aeq = np.hstack([Wm, -np.asarray(Q, float)[:, None]])
    Gt = np.hstack([G, np.zeros((G.shape[0], 1))])
    tpos = np.zeros((1, n))
    tpos[0, -1] = -1.0
    A = sp.csc_matrix(np.vstack([Aeq, tpos, Gt]))
    b = np.concatenate([np.zeros(6), [0.0], h])
    q = np.zeros(n)
    q[-1] = -1.0
    sol = clarabel.DefaultSolver(
        sp.csc_matrix((n, n)),
        q,
        A,
        b,
        [clarabel.ZeroConeT(6), clarabel.NonnegativeConeT(1)] + cones,
        _settings(),
    ).solve()
    status = str(sol.status)
    if status in ("Solved", "AlmostSolved"):
        return float(sol.x[-1])
    return {"DualInfeasible": np.inf, "PrimalInfeasible": -np.inf}.get(status, np.nan)


def random_model_grasp(rng, m, soft=True, bounds=True):
    P = rng.normal(size=(m, 3))
    P /= np.linalg.norm(P, axis=1)[:, None]
    N = -P + 0.3 * rng.normal(size=(m, 3))
    N /= np.linalg.norm(N, axis=1)[:, None]
    kw = {}
    if bounds:
        kw["min_normal_force"] = rng.uniform(0.0, 0.2, m) * (rng.random(m) < 0.5)
        kw["max_normal_force"] = np.where(rng.random(m) < 0.7, rng.uniform(1.0, 3.0, m), np.inf)
    if soft:
        kw["torsional_friction"] = rng.uniform(0.0, 0.1, m) * (rng.random(m) < 0.7)
    return Grasp(P, N, rng.uniform(0.3, 0.8, m), **kw)


# ----------------------------------------------------------------------------------
# solve_clarabel on the full model
# ----------------------------------------------------------------------------------
def test_clarabel_full_model_matches_an_independent_formulation():
    from flrs_core import certify, solve

    rng = np.random.default_rng(14)
    seen = {"converged": 0, "infeasible": 0}
    for trial in range(40):
        m = int(rng.integers(3, 7))
        g = random_model_grasp(rng, m)
        Q = rng.uniform(-1, 1, 6) * rng.choice([0.3, 1.0, 3.0])
        r = solve(g, Q, method="clarabel")
        status, F, tau = direct_min_norm(g, Q)
        if r.converged:
            seen["converged"] += 1
            assert status in ("Solved", "AlmostSolved")
            assert certify(g, Q, r.forces, r.torques)[0]
            X = np.concatenate([r.forces.ravel(), r.torques])
            Y = np.concatenate([F.ravel(), tau])
            # two interior-point answers of a problem that is often degenerate (bounds
            # and limits active): objectives to 1e-8, the minimizer to 1e-5
            gam = np.where(g.torsional_friction > 0, g.torsional_friction, 1.0)
            obj = [np.sum(a[: 3 * m] ** 2) + np.sum((a[3 * m :] / gam) ** 2) for a in (X, Y)]
            assert abs(obj[0] - obj[1]) <= 1e-8 * obj[1], trial
            assert np.linalg.norm(X - Y) <= 1e-5 * max(np.linalg.norm(Y), 1.0), trial
            assert np.all(r.friction_margin >= -1e-9 * max(np.linalg.norm(X), 1.0))
        else:
            assert r.status.value == "infeasible", r.message
            seen["infeasible"] += 1
            assert status == "PrimalInfeasible"
            _check_certificate(g, Q, r.certificate)
    assert seen["converged"] >= 10 and seen["infeasible"] >= 3, seen


def test_clarabel_full_model_agrees_with_slsqp_on_a_soft_grasp():
    from scipy.optimize import minimize

    from flrs_core import solve

    g = Grasp(
        FOUR["positions"][:2],
        FOUR["normals"][:2],
        0.5,
        max_normal_force=[4.0, 4.0],
        torsional_friction=[0.02, 0.05],
    )
    Q = np.array([0.0, 0.3, 0.2, 0.05, 0.0, 0.0])  # a moment about the contacts' axis
    r = solve(g, Q, method="clarabel")
    assert r.converged and np.any(np.abs(r.torques) > 1e-3)
    gam = g.torsional_friction

    def wrench(x):
        F, tau = x[:6].reshape(2, 3), x[6:]
        return np.concatenate([F.sum(0), np.cross(g.positions, F).sum(0) + tau @ g.normals])

    cons = [{"type": "eq", "fun": lambda x: wrench(x) - Q}]
    for i in range(2):

        def fn(x, i=i):
            return x[3 * i : 3 * i + 3] @ g.normals[i]

        def ft2(x, i=i):
            f = x[3 * i : 3 * i + 3]
            return np.sum((f - (f @ g.normals[i]) * g.normals[i]) ** 2)

        cons += [
            {"type": "ineq", "fun": lambda x, i=i: 0.25 * fn(x, i) ** 2 - ft2(x, i)},
            {"type": "ineq", "fun": lambda x, i=i: fn(x, i)},
            {"type": "ineq", "fun": lambda x, i=i: 4.0 - fn(x, i)},
            {"type": "ineq", "fun": lambda x, i=i: gam[i] * fn(x, i) - x[6 + i]},
            {"type": "ineq", "fun": lambda x, i=i: gam[i] * fn(x, i) + x[6 + i]},
        ]

    def objective(x):
        return np.sum(x[:6] ** 2) + np.sum((x[6:] / gam) ** 2)

    x0 = np.array([-1.0, 0, 0, 1.0, 0, 0, 0, 0])
    out = minimize(objective, x0, constraints=cons, method="SLSQP", options={"ftol": 1e-14})
    assert out.success
    X = np.concatenate([r.forces.ravel(), r.torques])
    np.testing.assert_allclose(X, out.x, atol=1e-5)


def _check_certificate(g, Q, d):
    """d . Q beats sigma_A(d), and sigma_A agrees with Clarabel maximizing d . wrench."""
    from flrs_core import support_function

    assert d is not None
    sig = support_function(g, d)
    assert d @ Q > sig + 1e-9 * np.linalg.norm(Q)
    ref = _direct_support(g, d)
    assert abs(sig - ref) <= 1e-6 * max(1.0, abs(ref)), (sig, ref)


def _direct_support(g, d):
    import clarabel
    import scipy.sparse as sp

    Wm, G, h, cones, _ = _direct_data(g)
    n = 4 * g.m
    sol = clarabel.DefaultSolver(
        sp.csc_matrix((n, n)), -(Wm.T @ d), sp.csc_matrix(G), h, cones, _settings()
    ).solve()
    if str(sol.status) == "DualInfeasible":
        return np.inf
    assert str(sol.status) == "Solved"
    return float(d @ (Wm @ np.asarray(sol.x)))


def test_support_function_matches_clarabel_and_is_inf_without_ceilings():
    from flrs_core import support_function

    rng = np.random.default_rng(3)
    for _ in range(20):
        g = random_model_grasp(rng, 4)
        g = Grasp(
            g.positions,
            g.normals,
            g.friction,
            min_normal_force=g.min_normal_force,
            max_normal_force=rng.uniform(1, 2, 4),
            torsional_friction=g.torsional_friction,
        )
        d = rng.normal(size=6)
        sig = support_function(g, d)
        ref = _direct_support(g, d)
        assert abs(sig - ref) <= 1e-6 * max(1.0, abs(ref))
    g = Grasp(**FOUR)  # no ceiling: a pushing direction is unbounded
    assert support_function(g, [-1.0, 0, 0, 0, 0, 0]) == np.inf


def test_infeasible_by_ceilings_and_by_minimum_grip_are_certified():
    from flrs_core import solve, support_function

    g = Grasp(**FOUR, max_normal_force=1.0)
    r = solve(g, [0, 0, 10.0, 0, 0, 0], method="clarabel")  # friction 0.4 x 4 N < 10 N
    assert r.status.value == "infeasible"
    _check_certificate(g, np.array([0, 0, 10.0, 0, 0, 0]), r.certificate)
    assert solve(g, [0, 0, 1.0, 0, 0, 0], method="clarabel").converged  # 1 N: fine
    # a minimum grip nothing can balance: contact 2 pushes -y with >= 1 N; the x-pair's
    # friction gives at most 2 x 0.4 x 1 N in +y.
    S = Grasp(
        FOUR["positions"][:3],
        FOUR["normals"][:3],
        min_normal_force=[0, 0, 1.0],
        max_normal_force=[1.0, 1.0, np.inf],
    )
    r = solve(S, np.zeros(6), method="clarabel")
    assert r.status.value == "infeasible"
    d = r.certificate
    assert d @ np.zeros(6) > support_function(S, d)  # sigma(d) < 0: no force set balances


def test_translated_and_scaled_grasps_give_the_same_answer():
    from flrs_core import solve, wrench_capacity

    rng = np.random.default_rng(5)
    g = random_model_grasp(rng, 4)
    Q = np.array([0.2, -0.1, 0.3, 0.05, 0.02, -0.04])
    r = solve(g, Q, method="clarabel")
    assert r.converged
    cap = wrench_capacity(g, Q)
    for shift, k in (([1e3, -2e3, 5e2], 1.0), ([0.0, 0.0, 0.0], 1e3), ([7.0, 1.0, 0], 1e-2)):
        c = np.asarray(shift)
        h = Grasp(
            g.positions * k + c,
            g.normals,
            g.friction,
            min_normal_force=g.min_normal_force,
            max_normal_force=g.max_normal_force,
            torsional_friction=g.torsional_friction * k,
        )
        Qh = np.concatenate([Q[:3], k * Q[3:] + np.cross(c, Q[:3])])
        s = solve(h, Qh, method="clarabel")
        assert s.converged
        # (the interior point's accuracy on the transformed data, see above)
        np.testing.assert_allclose(s.forces, r.forces, atol=1e-5 * np.linalg.norm(r.forces))
        np.testing.assert_allclose(s.torques, k * r.torques, atol=1e-5 * k)
        assert abs(wrench_capacity(h, Qh) - cap) <= 1e-7 * cap


# ----------------------------------------------------------------------------------
# certify and friction_margin with bounds and torsion
# ----------------------------------------------------------------------------------
def _squeezable():
    """Contacts 0 and 1 face each other along x: a squeeze k changes both normal forces
    by k without changing the wrench; equal torques on them cancel (n_0 = -n_1)."""
    return Grasp(
        **FOUR,
        friction=0.5,
        min_normal_force=0.5,
        max_normal_force=2.0,
        torsional_friction=[0.1, 0.1, 0.0, 0.0],
    )


def test_certify_refuses_each_violated_bound_and_torsion_limit():
    from flrs_core import certify, friction_margin, solve

    g = _squeezable()
    Q = np.array([0.0, 0.0, 0.2, 0.0, 0.0, 0.0])
    r = solve(g, Q, method="clarabel")
    assert r.converged
    F, tau = np.array(r.forces), np.array(r.torques)
    assert certify(g, Q, F, tau)[0]
    fn0 = F[0] @ g.normals[0]
    cases = {
        "max_normal_force": (2.0 - fn0 + 1e-6, 0.0),  # squeeze past the ceiling
        "min_normal_force": (0.5 - fn0 - 1e-6, 0.0),  # relax below the minimum grip
        "torsion limit": (0.0, 0.1 * fn0 + 1e-6),  # equal moments past gamma f_n
    }
    for what, (k, t) in cases.items():
        G = F.copy()
        G[0] += k * g.normals[0]
        G[1] += k * g.normals[1]
        T = tau.copy()
        T[0] += t
        T[1] += t
        ok, res, margins, reason = certify(g, Q, G, T)
        assert res <= 1e-12 and not ok and what in reason, (what, reason)
        assert np.min(margins) < 0.0
        np.testing.assert_allclose(friction_margin(g, G, T), margins)
    # a point contact that applies a moment is refused
    T = tau.copy()
    T[2] += 1e-3
    T[3] += 1e-3  # (n_2 = -n_3: no net moment)
    ok, _, margins, reason = certify(g, Q, F, T)
    assert not ok and "torsion" in reason and margins[2] == -np.inf


def test_margin_is_the_smallest_slack_and_unchanged_without_the_model():
    from flrs_core import friction_margin

    g0 = Grasp(**FOUR, friction=2.0)
    F = np.array([[-0.1, 0, 0.0], [0.1, 0, 0.0], [0, -1.0, 0.1], [0, 1.0, 0.1]])
    np.testing.assert_allclose(friction_margin(g0, F), [0.2, 0.2, 1.9, 1.9])
    g = Grasp(
        **FOUR,
        friction=2.0,
        min_normal_force=[0.05, 0, 0, 0],
        max_normal_force=[1, 1, 1.5, np.inf],
        torsional_friction=[0, 0.1, 0, 0],
    )
    tau = np.array([0.0, 0.005, 0.0, 0.0])
    # contact 0: min(0.2, 0.1 - 0.05, 1 - 0.1); 1: min(0.2, 0.1 - 0.005/0.1, 0.9);
    # 2: min(1.9, 1.5 - 1); 3: the cone only
    np.testing.assert_allclose(friction_margin(g, F, tau), [0.05, 0.05, 0.5, 1.9])


# ----------------------------------------------------------------------------------
# routing, torques, batches
# ----------------------------------------------------------------------------------
def test_flrs_refuses_soft_grasps_and_auto_routes_them():
    from flrs_core import solve, solve_batch

    soft = Grasp(**FOUR, torsional_friction=0.01)
    Q = np.array([0.1, 0.2, 0.3, 0.0, 0.0, 0.01])
    with pytest.raises(FLRSInputError, match="soft-finger contacts .contact 0 has torsional"):
        solve(soft, Q)
    with pytest.raises(FLRSInputError, match="soft-finger"):
        solve_batch(soft, [Q, Q], method="flrs")
    r = solve(soft, Q, method="auto")
    assert r.converged and r.requested_method == "auto" and r.method == "optimal"
    assert "FLRS skipped" in r.message and "soft fingers" in r.message
    b = solve_batch(soft, [Q, 2 * Q], method="auto")
    assert b.converged.all() and b.torques.shape == (2, 4)
    np.testing.assert_allclose(b.torques[0], r.torques)
    with pytest.raises(FLRSInputError, match="unknown option"):
        solve(soft, Q, method="auto", tol=1e-3)


def test_flrs_solves_bounded_grasps_and_auto_falls_back_to_the_bounded_model():
    """FLRS handles normal force bounds (tests/core/test_flrs_bounds.py); ``auto`` answers
    by FLRS when it converges, by the exact solver of the bounded model otherwise."""
    from flrs_core import Status, certify, solve, solve_batch

    bounded = Grasp(**FOUR, max_normal_force=5.0)
    Q = np.array([0.1, 0.2, 0.3, 0.0, 0.0, 0.01])
    r = solve(bounded, Q, method="flrs")
    assert r.method == "flrs" and r.status in (Status.CONVERGED, Status.NOT_CONVERGED)
    a = solve(bounded, Q, method="auto")
    assert a.converged and a.requested_method == "auto"
    assert a.method == ("flrs" if r.converged else "clarabel")
    assert certify(bounded, Q, a.forces)[0]
    b = solve_batch(bounded, [Q, 2 * Q], method="auto")
    assert b.converged.all()
    np.testing.assert_array_equal(b.forces[0], a.forces)
    # a ceiling FLRS cannot meet: the exact model answers, and says FLRS did not converge
    tight = Grasp(**FOUR, max_normal_force=1e-3)
    t = solve(tight, Q, method="auto")
    assert t.method != "flrs" and t.fallbacks == 1 and t.message.startswith("FLRS not converged")


def test_point_contact_results_report_zero_torques_from_every_method():
    from flrs_core import SEED_GRASPS, solve, solve_batch

    g = SEED_GRASPS[3]
    Q = np.array([0.5, 0.2, 0.0, 0.0, 0.0, 0.1])
    for method in ("flrs", "optimal", "clarabel", "auto"):
        r = solve(g, Q, method=method)
        assert r.torques.shape == (3,) and not np.any(r.torques)
        assert not r.torques.flags.writeable and np.isnan(r.capacity)
        assert solve_batch(g, [Q, Q], method=method).torques.shape == (2, 3)


# ----------------------------------------------------------------------------------
# wrench capacity
# ----------------------------------------------------------------------------------
def test_capacity_matches_clarabel_direct_capacity_problem():
    from flrs_core import wrench_capacity

    rng = np.random.default_rng(21)
    finite = 0
    for _ in range(25):
        g = random_model_grasp(rng, int(rng.integers(3, 6)))
        Q = rng.uniform(-1, 1, 6)
        ours, ref = wrench_capacity(g, Q), direct_capacity(g, Q)
        if np.isfinite(ref):
            finite += 1
            assert abs(ours - ref) <= 1e-6 * ref + 1e-8, (ours, ref)
        else:
            assert ours == ref
    assert finite >= 10


def test_capacity_is_the_edge_of_the_holdable_multiples():
    from flrs_core import solve, wrench_capacity

    g = Grasp(**FOUR, max_normal_force=1.0)
    Q = np.array([0, 0, 1.0, 0, 0, 0])  # friction of 4 contacts x 0.4 x 1 N: 1.6 N
    cap = wrench_capacity(g, Q)
    assert abs(cap - 1.6) <= 1e-7
    assert solve(g, 0.999 * cap * Q, method="clarabel").converged
    assert solve(g, 1.001 * cap * Q, method="clarabel").status.value == "infeasible"
    r = solve(g, Q, method="clarabel", capacity=True)
    assert r.capacity == cap and r.converged
    assert np.isnan(solve(g, Q, method="clarabel").capacity)


def test_capacity_inf_zero_and_empty():
    from flrs_core import SEED_GRASPS, wrench_capacity

    Q = np.array([0.5, 0.2, 0.0, 0.0, 0.0, 0.1])
    assert wrench_capacity(SEED_GRASPS[3], Q) == np.inf  # no ceiling
    assert wrench_capacity(Grasp(**FOUR, max_normal_force=2.0), np.zeros(6)) == np.inf
    # only the zero multiple: a pull on two contacts that can only push up (+z) ...
    below = Grasp([[1.0, 0, 0], [-1.0, 0, 0]], [[0, 0, 1.0], [0, 0, 1.0]], max_normal_force=3.0)
    assert wrench_capacity(below, [0, 0, -1.0, 0, 0, 0]) == 0.0
    assert abs(direct_capacity(below, [0, 0, -1.0, 0, 0, 0])) <= 1e-8
    assert abs(wrench_capacity(below, [0, 0, 1.0, 0, 0, 0]) - 6.0) <= 1e-7
    # ... or a moment about the axis of two opposed contacts, outside their range
    two = Grasp(FOUR["positions"][:2], FOUR["normals"][:2], max_normal_force=3.0)
    assert wrench_capacity(two, [0, 0, 0, 1.0, 0, 0]) == 0.0
    soft = Grasp(
        FOUR["positions"][:2], FOUR["normals"][:2], torsional_friction=0.01, max_normal_force=3.0
    )
    assert abs(wrench_capacity(soft, [0, 0, 0, 1.0, 0, 0]) - 0.06) <= 1e-8  # 2 x 0.01 x 3
    # a minimum grip that cannot be balanced at zero wrench: -inf, not 0
    S = Grasp(
        FOUR["positions"][:3],
        FOUR["normals"][:3],
        min_normal_force=[0, 0, 1.0],
        max_normal_force=[1.0, 1.0, np.inf],
    )
    assert wrench_capacity(S, np.zeros(6)) == -np.inf
    assert wrench_capacity(S, [0, 1.0, 0, 0, 0, 0]) == -np.inf
    # pushing along -y with at least 1 N is what it holds, without a ceiling
    assert wrench_capacity(S, [0, -1.0, 0, 0, 0, 0]) == np.inf
    with pytest.raises(FLRSInputError, match="wrench"):
        wrench_capacity(S, [1.0, 2.0])
    with pytest.raises(FLRSInputError, match="cone_shift.*contact 0"):
        wrench_capacity(Grasp(**FOUR, max_normal_force=0.1), Q, cone_shift=0.5)


def test_compiled_capacity_kernel_matches_clarabel_when_every_contact_has_a_ceiling():
    from flrs_core import model, wrench_capacity

    rng = np.random.default_rng(8)
    by_kernel = 0
    for _ in range(30):
        m = int(rng.integers(3, 8))
        g = random_model_grasp(rng, m)
        g = Grasp(
            g.positions,
            g.normals,
            g.friction,
            min_normal_force=g.min_normal_force,
            max_normal_force=rng.uniform(0.5, 3.0, m),
            torsional_friction=g.torsional_friction,
        )
        Q = rng.uniform(-1, 1, 6)
        fr = g.frame
        Qn = model.kern.to_frame(fr.center, fr.length, Q.copy())[0]
        fast = model._capacity_fast(g, model._model(g), Qn, 0.0)
        ref = direct_capacity(g, Q)
        if fast is not None:
            by_kernel += 1
            assert fast == ref if np.isinf(ref) else abs(fast - ref) <= 1e-6 * ref + 1e-8
        ours = wrench_capacity(g, Q)
        assert ours == ref if np.isinf(ref) else abs(ours - ref) <= 1e-6 * ref + 1e-8
    assert by_kernel >= 20  # (the rest: Clarabel inside wrench_capacity)
