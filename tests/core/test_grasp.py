"""Grasp geometry (seed section 2.2, cf_ini.m, gf_ini.m, eq. 7.1) and its input checks."""

import pickle

import numpy as np
import pytest

from flrs_core import SEED_GRASPS, FLRSInputError, Grasp, sphere_grasp
from flrs_core.grasp import (
    contact_frame,
    cross_product_matrix,
    grasp_matrix,
    internal_force_directions,
)

TWO = dict(positions=[[1.0, 0, 0], [-1.0, 0, 0]], normals=[[-1.0, 0, 0], [1.0, 0, 0]])


def test_cross_product_matrix_is_the_cross_product():
    rng = np.random.default_rng(1)
    for _ in range(20):
        p, f = rng.normal(size=3), rng.normal(size=3)
        np.testing.assert_allclose(cross_product_matrix(p) @ f, np.cross(p, f), atol=1e-14)


def test_grasp_matrix_maps_forces_to_force_and_moment_about_origin():
    rng = np.random.default_rng(2)
    P = rng.normal(size=(4, 3))
    F = rng.normal(size=(4, 3))
    W = grasp_matrix(P)
    wrench = W @ F.reshape(-1)
    np.testing.assert_allclose(wrench[:3], F.sum(axis=0), atol=1e-13)
    np.testing.assert_allclose(wrench[3:], np.cross(P, F).sum(axis=0), atol=1e-13)


def test_seed_sphere_positions_match_eq_7_1():
    pos = np.array([[1, 0, 0], [0, -1, 0], [-1, 0, 0], [0, 0.7071, 0.7071], [0, 0.7071, -0.7071]])
    np.testing.assert_allclose(SEED_GRASPS[5].positions, pos, atol=1e-4)
    for m in (3, 4):
        np.testing.assert_allclose(SEED_GRASPS[m].positions, pos[:m], atol=1e-4)
    np.testing.assert_allclose(
        SEED_GRASPS[5].normals, -pos / np.linalg.norm(pos, axis=1)[:, None], atol=1e-4
    )


def test_contact_frames_are_right_handed_orthonormal_with_the_normal_first():
    g = SEED_GRASPS[5]
    for i in range(g.m):
        T = g.frames[i]
        np.testing.assert_allclose(T.T @ T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(T[:, 0], g.normals[i], atol=1e-15)
        # t2 = t1 x n, as cf_ini.m builds it
        np.testing.assert_allclose(np.cross(T[:, 1], T[:, 0]), T[:, 2], atol=1e-12)


def test_contact_frame_tangent_follows_cf_ini_axis_choice():
    # n = -x: cross(n, y) and cross(n, z) tie in norm; MATLAB takes the last (z).
    T = contact_frame(np.array([-1.0, 0, 0]))
    np.testing.assert_allclose(T[:, 1], np.cross([-1.0, 0, 0], [0, 0, 1.0]), atol=1e-15)


def test_grasp_frames_follow_the_axis_choice_for_every_contact_at_once():
    """The Grasp builds all frames in one vectorized pass: each must be what
    contact_frame gives for that normal (ties included) and what cf_ini.m's rule gives:
    t1 = n x e_a / |n x e_a| for the last axis a of largest norm, t2 = t1 x n."""
    normals = np.array(
        [
            [-1.0, 0, 0],
            [0, 1, 0],
            [0, 0, -1],
            [1, 1, 0],
            [0, 1, 1],
            [1, 1, 1],
            [0.3, -0.5, 0.8],
            [-0.9, 0.1, 0.2],
        ]
    )
    positions = np.array(
        [[np.cos(a), np.sin(a), 0.1 * k] for k, a in enumerate(np.linspace(0, 6, 8))]
    )
    g = Grasp(positions, normals, friction=0.5)
    for i, n in enumerate(g.normals):
        cands = [np.cross(n, e) for e in np.eye(3)]
        norms = [np.linalg.norm(c) for c in cands]
        a = max(k for k in range(3) if norms[k] >= max(norms) - 1e-15)
        t1 = cands[a] / norms[a]
        t2 = np.cross(t1, n) / np.linalg.norm(np.cross(t1, n))
        np.testing.assert_allclose(g.frames[i], np.column_stack((n, t1, t2)), atol=1e-15)
        np.testing.assert_allclose(g.frames[i], contact_frame(n), atol=1e-15)  # (n renormalized)


def test_pseudoinverse_reproduces_reachable_wrenches():
    for g in SEED_GRASPS.values():
        assert g.rank == 6
        Q = np.array([0.3, -0.2, 0.5, 0.1, 0.05, -0.2])
        np.testing.assert_allclose(g.grasp_matrix @ (g.pinv @ Q), Q, atol=1e-12)


def test_two_contacts_have_rank_five():
    assert Grasp(**TWO).rank == 5


def test_internal_force_pairs_are_in_the_null_space_of_W():
    g = SEED_GRASPS[5]
    e = internal_force_directions(g.positions)
    for i in range(g.m):
        for j in range(g.m):
            if i == j:
                continue
            F = np.zeros((g.m, 3))
            F[i] += e[i, j]
            F[j] -= e[i, j]
            np.testing.assert_allclose(g.grasp_matrix @ F.reshape(-1), 0, atol=1e-14)
            np.testing.assert_allclose(np.linalg.norm(e[i, j]), 1.0)
            np.testing.assert_allclose(e[i, j], -e[j, i])


def test_normals_are_normalized_and_inputs_are_read_only():
    g = Grasp(TWO["positions"], [[-3.0, 0, 0], [0.5, 0, 0]], friction=[0.3, 0.6])
    np.testing.assert_allclose(np.linalg.norm(g.normals, axis=1), 1.0)
    np.testing.assert_array_equal(g.friction, [0.3, 0.6])
    for name in (
        "positions",
        "normals",
        "friction",
        "engagement",
        "bidirectional",
        "grasp_matrix",
        "pinv",
    ):
        with pytest.raises(ValueError):
            getattr(g, name)[0] = 0
        with pytest.raises(AttributeError):
            setattr(g, name, None)


def test_weighted_grasp_matrix_scales_each_contact_block_by_its_engagement():
    g = SEED_GRASPS[5].with_engagement([1, 0.5, 1, 0, 1])
    W, Ws = g.grasp_matrix, g.weighted_grasp_matrix
    np.testing.assert_allclose(Ws[:, 3:6], 0.5 * W[:, 3:6])
    np.testing.assert_allclose(Ws[:, 9:12], 0.0)
    np.testing.assert_allclose(Ws[:, :3], W[:, :3])


@pytest.mark.parametrize(
    "kwargs, argument, fragment",
    [
        (dict(positions=[[0, 0, 0]], normals=[[1, 0, 0]]), "positions", "at least 2"),
        (
            dict(positions=[[0, 0, 0], [0, 0, 0]], normals=[[1, 0, 0], [1, 0, 0]]),
            "positions",
            "coincide",
        ),
        (
            dict(positions=[[0, 0, 0], [1, 0, 0], [1, 0, 0]], normals=[[1, 0, 0]] * 3),
            "positions",
            "contacts 1 and 2 coincide",
        ),
        (
            dict(positions=[[0, 0, np.nan], [1, 0, 0]], normals=[[1, 0, 0]] * 2),
            "positions",
            "finite",
        ),
        (dict(positions=[[0, 0], [1, 0]], normals=[[1, 0, 0]] * 2), "positions", "(m, 3)"),
        (dict(positions="abc", normals=[[1, 0, 0]] * 2), "positions", "string"),
        (
            dict(positions=[[0, 0, 0], [1, 0, 0]], normals=[[0, 0, 0], [1, 0, 0]]),
            "normals",
            "zero length",
        ),
        (dict(positions=[[0, 0, 0], [1, 0, 0]], normals=[[1, 0, 0]]), "normals", "(2, 3)"),
        (
            dict(positions=[[0, 0, 0], [1, 0, 0]], normals=[[np.inf, 0, 0], [1, 0, 0]]),
            "normals",
            "finite",
        ),
        (
            dict(positions=[[0, 0, 0], [1, 0, 0]], normals=[[1, 0, 0]] * 2, friction=0.0),
            "friction",
            "> 0",
        ),
        (
            dict(positions=[[0, 0, 0], [1, 0, 0]], normals=[[1, 0, 0]] * 2, friction=[0.4, -1]),
            "friction",
            "contact 1",
        ),
        (
            dict(positions=[[0, 0, 0], [1, 0, 0]], normals=[[1, 0, 0]] * 2, friction=[0.4]),
            "friction",
            "shape",
        ),
        (
            dict(positions=[[0, 0, 0], [1, 0, 0]], normals=[[1, 0, 0]] * 2, engagement=[1, 1.5]),
            "engagement",
            "[0, 1]",
        ),
        (
            dict(positions=[[0, 0, 0], [1, 0, 0]], normals=[[1, 0, 0]] * 2, engagement=[1]),
            "engagement",
            "shape",
        ),
        (
            dict(positions=[[0, 0, 0], [1, 0, 0]], normals=[[1, 0, 0]] * 2, bidirectional=[1, 2]),
            "bidirectional",
            "booleans",
        ),
        (
            dict(positions=[[0, 0, 0], [1, 0, 0]], normals=[[1, 0, 0]] * 2, bidirectional=[True]),
            "bidirectional",
            "shape",
        ),
    ],
)
def test_bad_grasps_raise_errors_naming_the_argument(kwargs, argument, fragment):
    with pytest.raises(FLRSInputError) as info:
        Grasp(**kwargs)
    assert info.value.argument == argument
    assert fragment in str(info.value)
    assert isinstance(info.value, ValueError)


def test_sphere_grasp_checks_its_angles():
    with pytest.raises(FLRSInputError, match="elevation_deg"):
        sphere_grasp([0, 90], [0])
    with pytest.raises(FLRSInputError, match="radius"):
        sphere_grasp([0, 90], [0, 0], radius=0)


# --------------------------------------------------------------------------------------
# The compiled acceptance pass (grasp._accepted_inputs) against the full checks
# --------------------------------------------------------------------------------------
from flrs_core import grasp as grasp_module  # noqa: E402
from flrs_core.grasp import COINCIDENT_TOLERANCE  # noqa: E402


def _as_float64_arrays(kwargs):
    """The same inputs as float64 ndarrays where they convert (the fast path's types)."""
    out = {}
    for k, x in kwargs.items():
        try:
            a = np.asarray(x)
        except Exception:  # noqa: BLE001 (whatever numpy refuses, the oracle refuses too)
            a = None
        out[k] = (
            a.astype(np.float64)
            if a is not None and a.dtype.kind in "iuf" and k != "bidirectional"
            else x
        )
    return out


@pytest.mark.parametrize(
    "kwargs, argument, fragment",
    [
        (
            dict(positions=[[0, 0, 0], [0, 0, 0]], normals=[[1, 0, 0], [1, 0, 0]]),
            "positions",
            "coincide",
        ),
        (
            dict(positions=[[0, 0, 0], [1, 0, 0], [1, 0, 0]], normals=[[1, 0, 0]] * 3),
            "positions",
            "contacts 1 and 2 coincide",
        ),
        (
            dict(positions=[[0, 0, np.nan], [1, 0, 0]], normals=[[1, 0, 0]] * 2),
            "positions",
            "finite",
        ),
        (
            dict(positions=[[0, 0, 2e50], [1, 0, 0]], normals=[[1, 0, 0]] * 2),
            "positions",
            "exceeds",
        ),
        (dict(positions=[[0, 0, 0]], normals=[[1, 0, 0]]), "positions", "at least 2"),
        (
            dict(positions=[[0, 0, 0], [1, 0, 0]], normals=[[0, 0, 0], [1, 0, 0]]),
            "normals",
            "zero length",
        ),
        (
            dict(positions=[[0, 0, 0], [1, 0, 0]], normals=[[1e-13, 0, 0], [1, 0, 0]]),
            "normals",
            "zero length",
        ),
        (
            dict(positions=[[0, 0, 0], [1, 0, 0]], normals=[[np.inf, 0, 0], [1, 0, 0]]),
            "normals",
            "finite",
        ),
        (
            dict(
                positions=[[0, 0, 0], [1, 0, 0]], normals=[[1, 0, 0]] * 2, friction=np.float64(0.0)
            ),
            "friction",
            "> 0",
        ),
        (
            dict(positions=[[0, 0, 0], [1, 0, 0]], normals=[[1, 0, 0]] * 2, friction=float("nan")),
            "friction",
            "finite",
        ),
        (
            dict(positions=[[0, 0, 0], [1, 0, 0]], normals=[[1, 0, 0]] * 2, friction=[0.4, -1]),
            "friction",
            "contact 1",
        ),
        (
            dict(positions=[[0, 0, 0], [1, 0, 0]], normals=[[1, 0, 0]] * 2, friction=[0.4, 2e50]),
            "friction",
            "exceeds",
        ),
        (
            dict(positions=[[0, 0, 0], [1, 0, 0]], normals=[[1, 0, 0]] * 2, engagement=[1, 1.5]),
            "engagement",
            "[0, 1]",
        ),
        (
            dict(
                positions=[[0, 0, 0], [1, 0, 0]], normals=[[1, 0, 0]] * 2, engagement=[-0.0001, 1]
            ),
            "engagement",
            "[0, 1]",
        ),
        (
            dict(positions=[[0, 0, 0], [1, 0, 0]], normals=[[1, 0, 0]] * 2, engagement=[np.nan, 1]),
            "engagement",
            "finite",
        ),
    ],
)
def test_bad_float64_grasps_fall_through_to_the_full_checks(kwargs, argument, fragment):
    """As float64 arrays (the compiled pass's types), bad inputs are refused by that pass
    and then named exactly as the full checks name them."""
    kw = _as_float64_arrays(kwargs)
    assert (
        grasp_module._accepted_inputs(
            kw["positions"],
            kw["normals"],
            kw.get("friction", 0.4),
            kw.get("engagement"),
            kw.get("bidirectional"),
        )
        is None
    )
    with pytest.raises(FLRSInputError) as info:
        Grasp(**kw)
    assert info.value.argument == argument
    assert fragment in str(info.value)


def _both(P, N, mu=0.4, s=None, b=None):
    fast = grasp_module._accepted_inputs(P, N, mu, s, b)
    try:
        full = grasp_module._checked_inputs(P, N, mu, s, b)
    except FLRSInputError:
        full = None
    return fast, full


def test_accepted_inputs_equal_the_full_checks_on_random_grasps():
    rng = np.random.default_rng(11)
    accepted = 0
    for trial in range(400):
        m = int(rng.integers(2, 12))
        P = rng.normal(size=(m, 3)) * 10.0 ** rng.uniform(-6, 6)
        N = rng.normal(size=(m, 3)) * 10.0 ** rng.uniform(-10, 100)  # (floor: 1e-12)
        mu = rng.uniform(0.05, 2.0, size=m)
        s = rng.uniform(0, 1, size=m) if trial % 3 == 0 else None
        b = rng.random(m) < 0.3 if trial % 4 == 0 else None
        fast, full = _both(P, N, mu, s, b)
        assert full is not None
        assert fast is not None, (P, N)
        accepted += 1
        # the same formulas, in the same order: the one buffer [P | N | mu | s], b, size
        P_full, N_full, mu_full, s_full, b_full, scale_full = full
        buf, b_fast, scale_fast = fast
        np.testing.assert_array_equal(
            buf, np.concatenate((P_full.ravel(), N_full.ravel(), mu_full, s_full))
        )
        np.testing.assert_array_equal(b_fast, b_full)
        assert scale_fast == scale_full
        assert not buf.flags.writeable and not b_fast.flags.writeable
    assert accepted == 400


def _layouts(a):
    """``a`` (float64) as C, Fortran-ordered, strided and read-only arrays."""
    f = np.asfortranarray(a)
    wide = np.zeros(a.shape[:-1] + (2 * a.shape[-1],))
    wide[..., ::2] = a
    ro = a.copy()
    ro.setflags(write=False)
    return {"C": a, "F": f, "strided": wide[..., ::2], "read-only": ro}


def _unaligned(a):
    """A read-only float64 copy of ``a`` whose data starts one byte off an 8-byte boundary
    (as ``np.frombuffer`` at an odd offset gives)."""
    raw = np.frombuffer(b"\0" + np.ascontiguousarray(a, dtype=np.float64).tobytes(), np.uint8)
    out = np.frombuffer(raw, dtype=np.float64, count=a.size, offset=1).reshape(a.shape)
    assert not out.flags.aligned
    return out


def test_the_compiled_pass_takes_float64_arrays_of_every_layout_as_the_c_ones():
    """Fortran-ordered, strided and read-only float64 inputs are taken by the compiled
    pass itself (not the full checks), into the same buffer bit for bit."""
    rng = np.random.default_rng(21)
    m = 5
    P = rng.normal(size=(m, 3))
    N = -P * rng.uniform(0.5, 2.0, size=(m, 1))
    mu = rng.uniform(0.2, 1.0, size=m)
    s = rng.uniform(0.1, 1.0, size=m)
    want, b_want, scale_want = grasp_module._accepted_inputs(P, N, mu, s, None)
    for name in ("F", "strided", "read-only"):
        got = grasp_module._accepted_inputs(
            _layouts(P)[name],
            _layouts(N)[name],
            _layouts(mu[:, None])[name][:, 0],
            _layouts(s[:, None])[name][:, 0],
            None,
        )
        assert got is not None, name
        np.testing.assert_array_equal(got[0], want, err_msg=name)
        assert got[2] == scale_want and not got[0].flags.writeable
        g = Grasp(_layouts(P)[name], _layouts(N)[name], mu)
        np.testing.assert_array_equal(g._buf, Grasp(P, N, mu)._buf, err_msg=name)


@pytest.mark.parametrize(
    "change",
    [
        "positions (m, 4)",
        "normals (m + 1, 3)",
        "normals (m, 2)",
        "friction (m + 1,)",
        "friction (0,)",
        "engagement (0,)",
        "engagement (m - 1,)",
        "positions float32",
        "normals int",
        "positions big-endian",
        "normals 3-d",
        "friction 2-d",
        "friction float32",
        "engagement big-endian",
        "positions unaligned",
        "normals unaligned",
        "friction unaligned",
    ],
)
def test_inputs_of_another_shape_or_type_leave_the_compiled_pass_to_the_full_checks(change):
    """A wrong shape (checked in the compiled pass) or dtype, ndim or byte order (numba's
    dispatcher refuses the call) gives None, and Grasp() then converts what converts and
    names what does not, as the full checks alone do."""
    m = 4
    rng = np.random.default_rng(3)
    P = rng.normal(size=(m, 3))
    kw = dict(positions=P, normals=-P, friction=np.full(m, 0.5), engagement=None)
    what, layout = change.split(" ", 1)
    a = kw[what] if kw[what] is not None else np.ones(m)
    kw[what] = {
        "(m, 4)": np.hstack((P, np.ones((m, 1)))),
        "(m + 1, 3)": np.ones((m + 1, 3)),
        "(m, 2)": np.ones((m, 2)),
        "(m + 1,)": np.full(m + 1, 0.5),
        "(0,)": np.empty(0),
        "(m - 1,)": np.ones(m - 1),
        "float32": a.astype(np.float32),
        "int": a.round().astype(np.int64),
        "big-endian": a.astype(">f8"),
        "3-d": a[None],
        "2-d": a[None],
        "unaligned": _unaligned(a),
    }[layout]
    assert (
        grasp_module._accepted_inputs(
            kw["positions"], kw["normals"], kw["friction"], kw["engagement"], None
        )
        is None
    )
    try:
        full = grasp_module._checked_inputs(
            kw["positions"], kw["normals"], kw["friction"], kw["engagement"], None
        )
    except FLRSInputError as exc:
        with pytest.raises(FLRSInputError) as info:
            Grasp(**kw)
        assert info.value.argument == exc.argument == what and str(info.value) == str(exc)
    else:  # (a dtype or byte order that converts: the same grasp as from float64)
        g = Grasp(**kw)
        np.testing.assert_array_equal(g.positions, full[0])
        np.testing.assert_array_equal(g.normals, full[1])


def test_accepted_inputs_never_accept_what_the_full_checks_refuse_at_the_boundaries():
    """Near-coincident contacts and near-zero normals, within rounding of the tolerances:
    the compiled pass may refuse what is fine (the full checks then accept it), never the
    other way round."""
    rng = np.random.default_rng(5)
    outcomes = {"both accept": 0, "both refuse": 0, "full only": 0}
    for _ in range(600):
        m = int(rng.integers(2, 6))
        P = rng.normal(size=(m, 3))
        N = rng.normal(size=(m, 3))
        kind = rng.integers(0, 2)
        if kind == 0:  # contact 1 placed at COINCIDENT_TOLERANCE * scale from contact 0
            for _ in range(3):  # (scale moves a little with P[1]: iterate to the boundary)
                scale = np.max(np.linalg.norm(P - P.mean(axis=0), axis=1))
                d = rng.normal(size=3)
                P[1] = P[0] + d / np.linalg.norm(d) * COINCIDENT_TOLERANCE * scale * (
                    1.0 + rng.uniform(-3e-6, 3e-6)
                )
        else:  # a normal at the zero-length floor 1e-12 max(1, max |n|)
            N[0] = rng.normal(size=3)
            N[0] *= (
                1e-12
                * max(1.0, np.max(np.abs(N)))
                / np.max(np.abs(N[0]))
                * (1.0 + rng.uniform(-3e-6, 3e-6))
                * np.linalg.norm(N[0] / np.max(np.abs(N[0])))
            )
        fast, full = _both(P, N)
        assert not (fast is not None and full is None), (P, N)
        if fast is not None:
            outcomes["both accept"] += 1
        elif full is None:
            outcomes["both refuse"] += 1
        else:
            outcomes["full only"] += 1
    # the scan reaches both sides of each boundary
    assert min(outcomes.values()) > 0, outcomes


def test_unusual_input_types_take_the_full_checks_and_give_the_same_grasp():
    P = [[1.0, 0, 0], [0, 1, 0], [-1, 0, 0]]
    N = [[-1.0, 0, 0], [0, -1, 0], [1, 0, 0]]
    reference = Grasp(np.array(P), np.array(N), 0.5)
    for args in (
        (P, N, 0.5),
        (np.array(P, dtype=np.float32), N, 0.5),
        (np.array(P), N, np.array([1, 1, 1]) / 2),
        (np.asfortranarray(np.array(P)), np.array(N)[:, :], np.float64(0.5)),
        (np.array(P), np.array(N), np.array([0.5, 0.5, 0.5])),
    ):
        g = Grasp(*args)
        np.testing.assert_array_equal(g.positions, reference.positions)
        np.testing.assert_array_equal(g.normals, reference.normals)
        np.testing.assert_array_equal(g.friction, reference.friction)
        assert g.scale == reference.scale


def test_derived_attributes_are_computed_once_on_first_use_and_match_their_definitions():
    g = SEED_GRASPS[5].with_engagement([1, 0.5, 1, 0, 1])
    W = g.grasp_matrix
    assert g._pinv is None and g._frames is None and g._rank is None and g._e is None
    np.testing.assert_allclose(g.pinv, np.linalg.pinv(W), atol=1e-14)
    Ws = W * np.repeat(g.engagement, 3)[None, :]
    np.testing.assert_array_equal(g.weighted_grasp_matrix, Ws)
    np.testing.assert_allclose(g.weighted_pinv, np.linalg.pinv(Ws), atol=1e-14)
    assert g.rank == np.linalg.matrix_rank(W) == 6
    for name in ("pinv", "weighted_grasp_matrix", "weighted_pinv", "frames", "internal_directions"):
        first = getattr(g, name)
        assert getattr(g, name) is first
        assert not first.flags.writeable
    np.testing.assert_array_equal(g.frames[2], contact_frame(g.normals[2]))
    e = g.internal_directions
    np.testing.assert_allclose(
        e[0, 1], (g.positions[1] - g.positions[0]) / np.linalg.norm(g.positions[1] - g.positions[0])
    )
    full = Grasp(g.positions, g.normals, g.friction)
    assert full.weighted_pinv is full.pinv  # all engaged: the same matrix


def test_pickled_grasp_comes_back_read_only_and_bit_for_bit():
    import pickle

    g = SEED_GRASPS[4].with_engagement([1, 0.5, 1, 0])
    _ = g.pinv  # a derived array computed before pickling
    h = pickle.loads(pickle.dumps(g))
    for name in (
        "positions",
        "normals",
        "friction",
        "engagement",
        "bidirectional",
        "grasp_matrix",
        "pinv",
        "frames",
        "internal_directions",
    ):
        a, b = getattr(g, name), getattr(h, name)
        np.testing.assert_array_equal(a, b)
        with pytest.raises(ValueError):
            b[0] = 0  # read-only again: derived arrays stay consistent with W
    assert (h.m, h.rank, h.scale) == (g.m, g.rank, g.scale)


def test_a_grasp_holds_one_read_only_buffer_and_views_it_when_asked():
    """The arrays of a Grasp are read-only C-contiguous views of its one buffer (made on
    first access, then the same object), whatever path built it; W is made when asked
    and equals grasp_matrix(positions) bit for bit."""
    from flrs_core.grasp import grasp_matrix

    rng = np.random.default_rng(3)
    P = rng.normal(size=(5, 3))
    N = rng.normal(size=(5, 3))
    mu = rng.uniform(0.2, 1.0, size=5)
    s = rng.uniform(0.1, 1.0, size=5)
    fast = Grasp(P, N, mu, engagement=s)
    lists = Grasp(P.tolist(), N.tolist(), mu.tolist(), engagement=s.tolist())
    for g in (fast, lists):
        assert g._positions is None and g._W is None  # nothing made before it is asked for
        views = (g.positions, g.normals, g.friction, g.engagement)
        for a in views:
            assert np.shares_memory(a, g._buf)
            assert a.flags.c_contiguous and not a.flags.writeable and a.dtype == np.float64
        assert all(
            getattr(g, name) is a
            for name, a in zip(("positions", "normals", "friction", "engagement"), views)
        )
        np.testing.assert_array_equal(g.positions, P)
        np.testing.assert_array_equal(g.friction, mu)
        np.testing.assert_array_equal(g.engagement, s)
        np.testing.assert_array_equal(g.grasp_matrix, grasp_matrix(P))
        assert not g.grasp_matrix.flags.writeable
        assert not g.bidirectional.flags.writeable and not g.bidirectional.any()
        with pytest.raises(ValueError):
            g._buf[0] = 1.0
    np.testing.assert_array_equal(fast._buf, lists._buf)
    assert fast.scale == lists.scale
    # the caller's arrays are copied, never frozen or shared
    b = np.array([True, False, False, False, False])
    g = Grasp(P, N, mu, bidirectional=b)
    assert P.flags.writeable and b.flags.writeable and not np.shares_memory(g._buf, P)
    b[1] = True
    assert not g.bidirectional[1]


_P3, _N3 = SEED_GRASPS[3].positions, SEED_GRASPS[3].normals


@pytest.mark.parametrize(
    "kw, argument, contact",
    [
        ({"normals": np.vstack([_N3[:2], [0.0, 0.0, 0.0]])}, "normals", 2),
        ({"friction": [0.4, -1.0, 0.4]}, "friction", 1),
        ({"engagement": [2.0, 1.0, 1.0]}, "engagement", 0),
        ({"min_normal_force": [0.0, -1.0, 0.0]}, "min_normal_force", 1),
        ({"max_normal_force": [1.0, 1.0, np.nan]}, "max_normal_force", 2),
        ({"min_normal_force": [0, 0, 2.0], "max_normal_force": 1.0}, "min_normal_force", 2),
        (
            {"bidirectional": [False, True, False], "torsional_friction": [0.0, 0.01, 0.0]},
            "torsional_friction",
            1,
        ),
        ({"positions": np.vstack([_P3[:2], _P3[:1]])}, "positions", None),  # two coincide
        ({"friction": [0.4, 0.4]}, "friction", None),  # a shape, not one contact
    ],
)
def test_a_refusal_names_the_contact_and_survives_pickling(kw, argument, contact):
    args = {"positions": _P3, "normals": _N3, "friction": 0.4, **kw}
    with pytest.raises(FLRSInputError) as info:
        Grasp(**args)
    err = info.value
    assert (err.argument, err.contact) == (argument, contact), str(err)
    if contact is not None:
        assert f"contact {contact}" in str(err) and "np." not in str(err), str(err)
    back = pickle.loads(pickle.dumps(err))  # (a Dask worker's error reaches its caller)
    assert type(back) is FLRSInputError and str(back) == str(err)
    assert (back.argument, back.contact) == (argument, contact)
