"""The contact model beyond point contacts (issue 14): normal force bounds, soft fingers,
the support function of the admissible set and the wrench capacity.

Contact i (engaged, ``s_i > 0``) may apply a force ``f_i`` [N] and, with torsional
friction ``gamma_i > 0`` [m] (a soft finger, Murray, Li and Sastry 1994), a moment
``tau_i`` [N m] about its normal ``n_i``; the admissible set ``A_i`` is

* a contact with a friction cone: ``||f_t,i|| <= mu_i (f_n,i - c s_i)``,
  ``|tau_i| <= gamma_i (f_n,i - c s_i)`` and ``lo_i <= f_n,i <= hi_i``, with
  ``f_n,i = n_i . f_i``, ``c`` the ``cone_shift`` [N] (the whole soft-finger set moves
  with the cone apex; the bounds are on the physical normal force);
* a bi-directional contact (appendix A.3): ``||f_i|| <= hi_i`` (``tau_i = 0``);
* a disengaged contact (``s_i = 0``): ``f_i = 0``.

The object wrench is ``sum_i W_i f_i + (0, tau_i n_i)``, extending eq. (2.10).  The
minimum-norm problem (eq. 2.30 extended) minimizes
``sum_i w_i (||f_i||^2 + (tau_i / gamma_i)^2)``: a moment is weighed by the normal force
it costs.  ``docs/design.md`` ("The contact model and wrench capacity") has the reasoning.

Functions
---------
* :func:`support_function` - ``sigma(d) = sup { d . (W F + T tau) : (F, tau) in A }``,
  closed form per contact; a certificate ``d`` of infeasibility has ``d . Q > sigma(d)``.
* :func:`solve_model_clarabel` - the minimum-norm answer of the full model by Clarabel
  (``exact.solve_clarabel`` calls it for grasps with bounds or soft fingers).
* :func:`wrench_capacity` - the largest ``t >= 0`` with ``t Q`` holdable.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp

from . import _frame_kernel as kern
from . import _validation as v
from ._grasp_cache import grasp_cache
from .errors import FLRSInputError
from .grasp import Grasp
from .grasp import _grasp_matrix as grasp_matrix
from .result import Status, certify

__all__ = [
    "support_function",
    "model_certificate_quality",
    "solve_model_clarabel",
    "wrench_capacity",
    "capacity_problem",
    "CAPACITY_RTOL",
]

#: A certificate must beat the support function by this much, relative to the force
#: scale ``max(||Q''||, largest finite bound, c)`` of a unit direction (grasp's frame).
CERTIFICATE_RTOL = 1e-9
#: Relative accuracy of :func:`wrench_capacity` (Clarabel's tolerances, 1e-10, scaled).
CAPACITY_RTOL = 1e-8
_NULL_TOL = 1e-12


def _grasp(grasp) -> Grasp:
    if not isinstance(grasp, Grasp):
        raise FLRSInputError("grasp", f"expected a flrs_core.Grasp, got {type(grasp).__name__}")
    return grasp


def _shift(grasp: Grasp, cone_shift) -> float:
    """``cone_shift`` checked; refused where the shifted apex lies above a contact's
    normal force ceiling (the contact's admissible set would be empty)."""
    c = v.real_scalar(cone_shift, "cone_shift", low=0.0, high=v.MAGNITUDE_LIMIT)
    if c > 0.0:
        apex = c * grasp.engagement
        bad = (~grasp.bidirectional) & (grasp.engagement > 0) & (apex > grasp.max_normal_force)
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            raise FLRSInputError(
                "cone_shift",
                f"the shifted cone apex c s_i = {apex[i]:.6g} N of contact {i} lies above its "
                f"max_normal_force {grasp.max_normal_force[i]:.6g} N: no admissible force",
            )
    return c


def _contact_kinds(grasp: Grasp):
    """Index arrays (cone contacts, bi-directional contacts), engaged ones only."""
    on = grasp.engagement > 0.0
    return np.flatnonzero(on & ~grasp.bidirectional), np.flatnonzero(on & grasp.bidirectional)


def _frame_direction(grasp: Grasp, d) -> np.ndarray:
    fr = grasp.frame
    return kern.dual_to_frame(fr.center, fr.length, np.array(d, dtype=np.float64))


def _support_in_frame(grasp: Grasp, dn: np.ndarray, c: float) -> float:
    """:func:`support_function` of ``dn`` (6,), a direction of the grasp's frame."""
    fr = grasp.frame
    q, n = fr.positions, grasp.normals
    Y = dn[:3][None, :] + np.cross(dn[3:][None, :], q)  # y_i = W''_i^T d'' (m, 3)
    cone, free = _contact_kinds(grasp)
    total = 0.0
    if cone.size:
        y = Y[cone]
        yn = np.einsum("ij,ij->i", y, n[cone])
        yt = np.linalg.norm(y - yn[:, None] * n[cone], axis=1)
        ytau = n[cone] @ dn[3:]  # the moment tau''_i n_i of the frame: d'' . (0, n_i)
        k = grasp.friction[cone] * yt + fr.torsional_friction[cone] * np.abs(ytau)
        slope = yn + k
        apex = c * grasp.engagement[cone]
        lo = np.maximum(grasp.min_normal_force[cone], apex)
        hi = grasp.max_normal_force[cone]
        up = slope > 0.0
        if np.any(up & np.isinf(hi)):
            return math.inf
        fn = np.where(up, hi, lo)
        total += float(np.sum(fn * yn + (fn - apex) * k))
    if free.size:
        ynorm = np.linalg.norm(Y[free], axis=1)
        hi = grasp.max_normal_force[free]
        if np.any(np.isinf(hi) & (ynorm > 0.0)):
            return math.inf
        total += float(np.sum(np.where(ynorm > 0.0, hi * ynorm, 0.0)))
    return total


def support_function(grasp, direction, cone_shift: float = 0.0) -> float:
    """``sigma_A(d) = sup { d . (W F + sum_i (0, tau_i n_i)) : (F, tau) admissible }``.

    The largest component along ``d`` (6,) (force [1/N... any units], object frame) of a
    wrench the grasp can hold, eq. (2.10) with the soft-finger moments; ``+inf`` where
    no ceiling bounds it.  Per contact with a cone, with ``y = W_i^T d``,
    ``k = mu_i ||y_t|| + gamma_i |d_m . n_i|`` and the apex ``a = c s_i``: the sup over
    ``f_n in [max(lo_i, a), hi_i]`` of ``f_n y_n + (f_n - a) k``, attained at an end
    (at ``hi_i`` when ``y_n + k > 0``, ``+inf`` if it is infinite); a bi-directional
    contact adds ``hi_i ||y||``.  Computed in the grasp's frame (:mod:`flrs_core.frame`).

    A direction ``d`` with ``d . Q > sigma_A(d)`` proves that no admissible forces hold
    ``Q`` (separating hyperplane): the certificates of :func:`solve_model_clarabel`.
    """
    g = _grasp(grasp)
    d = v.real_array(direction, "direction", shape=(6,))
    c = _shift(g, cone_shift)
    return _support_in_frame(g, _frame_direction(g, d), c)


def _force_scale(grasp: Grasp, Qn: np.ndarray, c: float) -> float:
    """``max(||Q''||, finite bounds of engaged contacts, c)`` [N], or 1 if all are 0."""
    on = grasp.engagement > 0.0
    hi = grasp.max_normal_force[on]
    parts = [float(np.linalg.norm(Qn)), c, float(np.max(grasp.min_normal_force[on], initial=0))]
    parts.append(float(np.max(hi[np.isfinite(hi)], initial=0.0)))
    s = max(parts)
    return s if s > 0.0 else 1.0


def model_certificate_quality(grasp, wrench, certificate, cone_shift: float = 0.0):
    """Check a certificate of infeasibility against the support function.

    ``(valid, gap)``: ``gap = d'' . Q'' - sigma_A(d'')`` for the certificate as a unit
    direction ``d''`` of the grasp's frame [N]; valid when
    ``gap > CERTIFICATE_RTOL * max(||Q''||, largest finite bound, c)``.
    """
    g = _grasp(grasp)
    Q = v.real_array(wrench, "wrench", shape=(6,))
    d = v.real_array(certificate, "certificate", shape=(6,))
    c = _shift(g, cone_shift)
    return _verdict(g, Q, d, c)


def _verdict(grasp: Grasp, Q, d, c):
    fr = grasp.frame
    dn = _frame_direction(grasp, d)
    nd = float(np.linalg.norm(dn))
    if not nd > 0.0 or not math.isfinite(nd):
        return False, -math.inf
    dn = dn / nd
    Qn = kern.to_frame(fr.center, fr.length, np.array(Q, dtype=np.float64))[0]
    gap = float(dn @ Qn) - _support_in_frame(grasp, dn, c)
    return bool(gap > CERTIFICATE_RTOL * _force_scale(grasp, Qn, c)), gap


# ----------------------------------------------------------------------------------
# The conic data of the model in the grasp's frame
# ----------------------------------------------------------------------------------
def _wrench_map(grasp: Grasp):
    """``(M, engaged, soft, cone, free)``: the model's wrench map ``M`` (6, n) in the
    grasp's frame, ``M x = sum_i W''_i f_i + (0, gamma''_i u_i n_i)`` for the variables of
    :class:`_Model` (three force components per engaged contact, then ``u_i = tau_i /
    gamma_i`` per soft contact), and the index arrays of the engaged, soft, cone and
    bi-directional contacts."""
    fr = grasp.frame
    cone, free = _contact_kinds(grasp)
    eng = np.sort(np.concatenate([cone, free]))
    soft = cone[grasp.torsional_friction[cone] > 0.0]
    nf = 3 * eng.size
    M = np.zeros((6, nf + soft.size))
    M[:, :nf] = grasp_matrix(fr.positions).reshape(6, grasp.m, 3)[:, eng, :].reshape(6, nf)
    for j, i in enumerate(soft):
        M[3:, nf + j] = fr.torsional_friction[i] * grasp.normals[i]
    return M, eng, soft, cone, free


def _range_basis(M: np.ndarray) -> np.ndarray:
    """An orthonormal basis (6, rank) of range(M), C-contiguous (singular values above
    1e-12 of the largest)."""
    U, sv, _ = np.linalg.svd(M) if M.shape[1] else (np.eye(6), np.zeros(0), None)
    rank = int(np.sum(sv > 1e-12 * max(float(sv[0]) if sv.size else 0.0, 1e-300)))
    return np.ascontiguousarray(U[:, :rank])


class _Model:
    """Variables ``x = (f_e (3 per engaged contact), u (one per soft contact))``,
    ``u_i = tau_i / gamma_i`` [N]; ``M x`` is the wrench in the grasp's frame.  Rows of
    ``A x + s = b``: nonnegative rows (torsion, bounds) then second-order cones
    (friction cones, bi-directional ceilings).  ``b`` depends on the force scale
    ``sigma`` and the shift: :meth:`rhs`."""

    def __init__(self, grasp: Grasp):
        M, eng, soft, cone, free = _wrench_map(grasp)
        self.grasp = grasp
        self.n, self.nf = M.shape[1], 3 * eng.size
        self.engaged, self.soft = eng, soft
        self.cone = cone
        self.free = free
        self.col = {int(i): 3 * j for j, i in enumerate(eng)}
        self.M = M
        self.basis = _range_basis(M)
        self.G = np.zeros((0, self.n))  # the conic rows, made on first use (conic())
        self.built = False

    def conic(self) -> _Model:
        """Build the inequality rows (Clarabel's data) if not yet built; returns self."""
        if self.built:
            return self
        grasp, n, nf, col = self.grasp, self.n, self.nf, self.col
        cone, free, soft = self.cone, self.free, self.soft
        nn_rows, nn_b = [], []  # (row, (kind, contact)) for b
        T = grasp.frames
        for j, i in enumerate(soft):  # |u| <= n.f - a
            for sgn in (1.0, -1.0):
                r = np.zeros(n)
                r[col[int(i)] : col[int(i)] + 3] = -grasp.normals[i]
                r[nf + j] = sgn
                nn_rows.append(r)
                nn_b.append(("apex", int(i)))
        for i in cone:
            k = col[int(i)]
            if math.isfinite(grasp.max_normal_force[i]):
                r = np.zeros(n)
                r[k : k + 3] = grasp.normals[i]
                nn_rows.append(r)
                nn_b.append(("hi", int(i)))
            if grasp.min_normal_force[i] > 0.0:
                r = np.zeros(n)
                r[k : k + 3] = -grasp.normals[i]
                nn_rows.append(r)
                nn_b.append(("lo", int(i)))
        soc_rows, soc_b, soc_sizes = [], [], []
        for i in cone:
            k = col[int(i)]
            blk = np.zeros((3, n))
            blk[0, k : k + 3] = -grasp.friction[i] * T[i][:, 0]
            blk[1, k : k + 3] = -T[i][:, 1]
            blk[2, k : k + 3] = -T[i][:, 2]
            soc_rows.append(blk)
            soc_b.append(("cone", int(i)))
            soc_sizes.append(3)
        for i in free:
            if math.isfinite(grasp.max_normal_force[i]):
                k = col[int(i)]
                blk = np.zeros((4, n))
                blk[1:, k : k + 3] = -np.eye(3)
                soc_rows.append(blk)
                soc_b.append(("ball", int(i)))
                soc_sizes.append(4)
        self.Mpinv = np.linalg.pinv(self.M) if n else np.zeros((0, 6))
        self.n_nonneg = len(nn_rows)
        self.soc_sizes = soc_sizes
        self.b_kinds = nn_b + soc_b
        self.G = np.vstack(nn_rows + soc_rows) if (nn_rows or soc_rows) else np.zeros((0, n))
        self.built = True
        return self

    def rhs(self, sigma: float, c: float) -> np.ndarray:
        """``b`` of the inequality rows for forces in units of ``sigma`` [N], shift c."""
        g = self.grasp
        b = np.zeros(self.G.shape[0])
        r = 0
        for kind, i in self.b_kinds[: self.n_nonneg]:
            if kind == "apex":
                b[r] = -c * g.engagement[i] / sigma
            elif kind == "hi":
                b[r] = g.max_normal_force[i] / sigma
            else:
                b[r] = -g.min_normal_force[i] / sigma
            r += 1
        for (kind, i), size in zip(self.b_kinds[self.n_nonneg :], self.soc_sizes):
            if kind == "cone":
                b[r] = -g.friction[i] * c * g.engagement[i] / sigma
            else:
                b[r] = g.max_normal_force[i] / sigma
            r += size
        return b

    def cones(self, n_eq: int):
        import clarabel

        out = [clarabel.ZeroConeT(n_eq)] if n_eq else []
        if self.n_nonneg:
            out.append(clarabel.NonnegativeConeT(self.n_nonneg))
        return out + [clarabel.SecondOrderConeT(k) for k in self.soc_sizes]

    def unpack(self, x: np.ndarray):
        """Forces (m, 3) [N] and torques (m,) [N m] of the variables x (scaled back)."""
        g = self.grasp
        F = np.zeros((g.m, 3))
        F[self.engaged] = x[: self.nf].reshape(-1, 3)
        tau = np.zeros(g.m)
        tau[self.soft] = x[self.nf :] * g.torsional_friction[self.soft]
        return F, tau


_MODELS: dict = {}


def _model(grasp: Grasp) -> _Model:
    """The conic data of ``grasp`` (cached per grasp object while it lives)."""
    import weakref

    key = id(grasp)
    hit = _MODELS.get(key)
    if hit is not None and hit[0]() is grasp:
        return hit[1]
    mod = _Model(grasp)
    # (the dict bound as a default: module globals may be None when it dies at exit)
    _MODELS[key] = (weakref.ref(grasp, lambda _r, k=key, c=_MODELS: c.pop(k, None)), mod)
    return mod


def _settings():
    from .exact import _clarabel_settings

    return _clarabel_settings()


# ----------------------------------------------------------------------------------
# Minimum-norm forces of the model (Clarabel)
# ----------------------------------------------------------------------------------
def solve_model_clarabel(grasp, wrench, *, cone_shift: float = 0.0, weights=None):
    """Minimum-norm forces and torques of the full contact model, by Clarabel.

    ``minimize 1/2 sum_i w_i (||f_i||^2 + (tau_i / gamma_i)^2)`` subject to
    ``W F + sum_i (0, tau_i n_i) = Q`` and ``(f_i, tau_i) in A_i`` (module docstring),
    in the grasp's frame with forces in units of :func:`_force_scale`; bounds and the
    torsion limit ``|tau| <= gamma (f_n - c s)`` are linear rows, cones second-order
    cones.  ``w_i = weights_i / s_i^2`` as in :func:`flrs_core.exact.solve_clarabel`.
    The answer is polished (least-norm correction of the wrench) and CONVERGED only if
    :func:`flrs_core.result.certify` accepts forces and torques; INFEASIBLE only with a
    certificate that beats the support function (:func:`model_certificate_quality`).
    ``optimal_verified`` is False (no duality-gap check for this model yet).

    Returns a :class:`~flrs_core.result.SolveResult` with ``method`` "clarabel" and
    ``torques`` filled.
    """
    from .exact import _check_wrench, _clarabel_result, _inverse_weights, kernel_inputs

    g = _grasp(grasp)
    Q = _check_wrench(wrench)
    c = _shift(g, cone_shift)
    data = kernel_inputs(g)
    winv = _inverse_weights(data, weights)
    mod = _model(g).conic()
    fr = g.frame
    m = g.m
    Qn = kern.to_frame(fr.center, fr.length, np.array(Q, dtype=np.float64))[0]
    zero = np.zeros((m, 3))

    def result(F, tau, status, msg, it, cert=None, dual=None):
        return _clarabel_result(g, Q, F, status, msg, it, cert, dual, False, tau)

    null = Qn - mod.basis @ (mod.basis.T @ Qn)
    nn = float(np.linalg.norm(null))
    sigma = _force_scale(g, Qn, c)
    if nn > _NULL_TOL * sigma or mod.n == 0:
        d = kern.dual_from_frame(fr.center, fr.length, np.array(null if nn > 0 else Qn))
        ok, gap = _verdict(g, Q, d, c) if np.any(d) else (False, 0.0)
        if ok:
            return result(
                zero,
                np.zeros(m),
                Status.INFEASIBLE,
                "no admissible forces produce this wrench; certificate verified: the wrench "
                f"has a component {nn:.3g} outside the range of the engaged contacts",
                0,
                d / np.linalg.norm(d),
            )
        if mod.n == 0:
            zero_ok = certify(g, Q, zero)[0]
            return result(
                zero,
                np.zeros(m),
                Status.CONVERGED if zero_ok else Status.FAILED,
                "no engaged contacts",
                0,
            )

    import clarabel

    r = mod.basis.shape[1]
    A = sp.csc_matrix(np.vstack([mod.basis.T @ mod.M, mod.G]))
    b = np.concatenate([mod.basis.T @ Qn / sigma, mod.rhs(sigma, c)])
    pw = np.concatenate([np.repeat(1.0 / winv[mod.engaged], 3), 1.0 / winv[mod.soft]])
    span = float(np.max(pw) / np.min(pw))
    alpha = float(np.min(pw) if span <= 1e4 else np.max(pw))
    P = sp.diags(pw / alpha, format="csc")
    solver = clarabel.DefaultSolver(P, np.zeros(mod.n), A, b, mod.cones(r), _settings())
    sol = solver.solve()
    status = str(sol.status)
    it = int(sol.iterations)
    z = np.asarray(sol.z, dtype=np.float64)
    if status in ("Solved", "AlmostSolved"):
        x = sigma * np.asarray(sol.x, dtype=np.float64)
        corr = mod.Mpinv @ (Qn - mod.M @ x)  # least-norm polish of the wrench
        ln = -alpha * sigma * (mod.basis @ z[:r]) if r else np.zeros(6)
        dual = kern.dual_from_frame(fr.center, fr.length, np.array(ln, dtype=np.float64))
        reason = ""
        for xx in (x + corr, x):
            F, tau = mod.unpack(xx)
            valid, _, _, reason = certify(g, Q, F, tau)
            if valid:
                return result(
                    F,
                    tau,
                    Status.CONVERGED,
                    f"clarabel: {status}; certified (forces, torques, bounds); optimality "
                    "not verified by a duality gap for this contact model",
                    it,
                    None,
                    dual,
                )
        return result(
            F,
            tau,
            Status.NOT_CONVERGED,
            f"clarabel: {status}, but the answer fails certification ({reason})",
            it,
            None,
            dual,
        )
    if status in ("PrimalInfeasible", "AlmostPrimalInfeasible"):
        dn = -(mod.basis @ z[:r]) if r else np.zeros(6)
        d = kern.dual_from_frame(fr.center, fr.length, np.array(dn, dtype=np.float64))
        if np.any(d):
            d = d / np.linalg.norm(d)
            ok, gap = _verdict(g, Q, d, c)
            if ok:
                return result(
                    zero,
                    np.zeros(m),
                    Status.INFEASIBLE,
                    "no admissible forces produce this wrench; certificate verified against "
                    f"the support function of the admissible set (margin {gap:.3g} N; "
                    f"clarabel: {status})",
                    it,
                    d,
                )
        return result(
            zero,
            np.zeros(m),
            Status.FAILED,
            f"clarabel: {status}, but its certificate does not verify",
            it,
        )
    return result(zero, np.zeros(m), Status.FAILED, f"clarabel: {status}", it)


# ----------------------------------------------------------------------------------
# Wrench capacity
# ----------------------------------------------------------------------------------
def capacity_problem(grasp, wrench, cone_shift: float = 0.0):
    """The capacity problem as Clarabel data, in the grasp's frame.

    ``maximize t`` over ``x = (f, u, t)`` subject to ``M (f, u) = t Q''/||Q''||``,
    ``(f, u)`` admissible, ``t >= 0`` (forces in units of the force scale ``sigma``).
    Returns ``(P, q, A, b, cones, sigma, qnorm)``: the capacity of the object-frame
    wrench is ``t* sigma / qnorm``.  Used by :func:`wrench_capacity`; exposed for tests.
    """
    import clarabel

    g = _grasp(grasp)
    Q = v.real_array(wrench, "wrench", shape=(6,), limit=v.MAGNITUDE_LIMIT)
    c = _shift(g, cone_shift)
    mod = _model(g).conic()
    fr = g.frame
    Qn = kern.to_frame(fr.center, fr.length, np.array(Q, dtype=np.float64))[0]
    qnorm = float(np.linalg.norm(Qn))
    sigma = _force_scale(g, np.zeros(6), c)
    n = mod.n + 1
    B = mod.basis  # independent rows: B^T (M x - t Q''/||Q''||) = 0 (Q'' in range(M))
    r = B.shape[1]
    Aeq = np.hstack([B.T @ mod.M, -(B.T @ (Qn / qnorm))[:, None]])
    Gt = np.hstack([mod.G, np.zeros((mod.G.shape[0], 1))])
    tneg = np.zeros((1, n))
    tneg[0, -1] = -1.0  # t >= 0, the first nonnegative row; then the model's
    A = np.vstack([Aeq, tneg, Gt])
    b = np.concatenate([np.zeros(r), [0.0], mod.rhs(sigma, c)])
    cones = [clarabel.ZeroConeT(r), clarabel.NonnegativeConeT(1 + mod.n_nonneg)] + [
        clarabel.SecondOrderConeT(k) for k in mod.soc_sizes
    ]
    q = np.zeros(n)
    q[-1] = -1.0
    return sp.csc_matrix((n, n)), q, sp.csc_matrix(A), b, cones, sigma, qnorm


def _capacity_tables(grasp: Grasp):
    """The kernel's per-grasp arrays (:mod:`flrs_core._capacity_kernel`) and the force
    scale, ``(q, n, mu, gam, lo, hi, kind, B, Bt, sigma)``, kept in the grasp's cache; ``()``
    when some engaged contact has no ceiling (the kernel needs a compact admissible
    set); made by one compiled call (:func:`flrs_core._capacity_kernel.capacity_setup`).
    Its ``B`` spans the range of :class:`_Model`'s wrench map, from the same singular
    value cut (a basis of the same range, to rounding)."""
    cache = grasp_cache(grasp)
    tables = cache.get("capacity_tables")
    if tables is not None:
        return tables
    from . import _capacity_kernel as ck

    fr = grasp.frame
    ok, kind, lo, hi, B, Bt, sigma = ck.capacity_setup(
        fr.positions,
        grasp.normals,
        fr.torsional_friction,
        grasp.engagement,
        grasp.bidirectional,
        grasp.min_normal_force,
        grasp.max_normal_force,
    )
    tables = (
        (fr.positions, grasp.normals, grasp.friction, fr.torsional_friction)
        + (lo, hi, kind, B, Bt, sigma)
        if ok
        else ()
    )
    cache["capacity_tables"] = tables
    return tables


def _capacity_fast(grasp: Grasp, Qn: np.ndarray, c: float):
    """The compiled capacity (smoothed Newton on the support function) of the wrench
    ``Qn`` (6,) of the grasp's frame, or None when it does not apply (a cone shift, a
    contact without ceiling, a zero wrench or one outside the range of the wrench map)
    or does not certify its answer to CAPACITY_RTOL (the caller then asks Clarabel)."""
    if c != 0.0:
        return None
    tables = _capacity_tables(grasp)
    if not tables:
        return None
    from . import _capacity_kernel as ck

    *arrays, sigma = tables
    status, lower, upper, qnorm = ck.capacity_of_wrench(*arrays, Qn, CAPACITY_RTOL, _NULL_TOL)
    if status == ck.CAP_EMPTY:
        return -math.inf
    if status != ck.CAP_OK:
        return None
    if upper <= 1e-12:
        # zero to rounding: admissible forces hold ~lower * q (status OK: residual and
        # gap below CAPACITY_RTOL), and no multiple beyond ``upper`` is holdable
        return 0.0
    return max(min(lower, upper), 0.0) * sigma / qnorm


def _holds_zero(grasp: Grasp, c: float) -> bool:
    """Whether the zero wrench can be held (every minimum grip balanced)."""
    r = solve_model_clarabel(grasp, np.zeros(6), cone_shift=c)
    return r.status is Status.CONVERGED


def wrench_capacity(grasp, wrench, *, cone_shift: float = 0.0) -> float:
    """The largest ``t >= 0`` such that ``t * wrench`` can be held by admissible forces.

    ``sup { t >= 0 : t Q = W F + sum_i (0, tau_i n_i), (F, tau) admissible }`` for the
    grasp's full contact model (friction cones, normal force bounds, soft fingers; the
    module docstring) and ``cone_shift`` c [N].  A capacity of 1 or more means the wrench
    itself can be held; ``1 / capacity`` is how much of the grasp's reach it uses.

    Returns
    -------
    float
        ``+inf`` when nothing bounds it (no ceiling limits this direction; always so
        for a zero wrench that can be held); ``0.0`` when only the zero multiple can be
        held; ``-inf`` when no multiple ``t >= 0`` at all can be held (the set is empty:
        e.g. a minimum grip that cannot be balanced at zero wrench and no multiple of
        the wrench that balances it) - never a 0 that looks like "only zero holdable".
        Accurate to about ``CAPACITY_RTOL`` relative.

    When every engaged contact has a ceiling and there is no cone shift: one call into
    the compiled kernel (:mod:`flrs_core._capacity_kernel`) on tables kept in the
    grasp's cache, which answers when its lower and upper bounds agree to
    CAPACITY_RTOL; otherwise, or when they do not, one Clarabel solve of the capacity
    problem (:func:`capacity_problem`).  docs/design.md, "The contact model and wrench
    capacity".

    Raises
    ------
    FLRSInputError for a non-Grasp, a malformed wrench or cone shift.
    """
    import clarabel

    g = _grasp(grasp)
    if (
        type(wrench) is np.ndarray
        and wrench.shape == (6,)
        and wrench.dtype == np.float64
        and bool(np.all(np.abs(wrench) <= v.MAGNITUDE_LIMIT))  # (False for NaN)
    ):
        Q = wrench.copy()  # the common case, without the general checks
    else:
        Q = v.real_array(wrench, "wrench", shape=(6,), limit=v.MAGNITUDE_LIMIT)
    c = 0.0 if (type(cone_shift) is float and cone_shift == 0.0) else _shift(g, cone_shift)
    fr = g.frame
    Qn = kern.to_frame(fr.center, fr.length, Q)[0]
    fast = _capacity_fast(g, Qn, c)  # (None for a zero wrench or one outside the range)
    if fast is not None:
        return fast
    if not np.any(Qn):
        return math.inf if _holds_zero(g, c) else -math.inf
    mod = _model(g)
    null = Qn - mod.basis @ (mod.basis.T @ Qn)
    if float(np.linalg.norm(null)) > _NULL_TOL * float(np.linalg.norm(Qn)):
        return 0.0 if _holds_zero(g, c) else -math.inf
    P, q, A, b, cones, sigma, qnorm = capacity_problem(g, Q, c)
    sol = clarabel.DefaultSolver(P, q, A, b, cones, _settings()).solve()
    status = str(sol.status)
    if status in ("Solved", "AlmostSolved"):
        t = max(float(sol.x[-1]), 0.0)
        if t <= CAPACITY_RTOL * sigma:
            # Zero, or rounding of zero?  The multiplier of the wrench rows is a
            # direction d (grasp's frame) with t <= sigma_A(d) / (d . Q''): an upper
            # bound.  Report 0 exactly when it shows the capacity is zero to rounding.
            z = np.asarray(sol.z, dtype=np.float64)[: mod.basis.shape[1]]
            d = mod.basis @ z
            dq = float(d @ Qn)
            if dq < 0.0:
                d, dq = -d, -dq
            if dq > 0.0 and _support_in_frame(g, d, c) <= 1e-12 * sigma * np.linalg.norm(d):
                return 0.0
        return t * sigma / qnorm
    if status in ("DualInfeasible", "AlmostDualInfeasible"):
        return math.inf
    if status in ("PrimalInfeasible", "AlmostPrimalInfeasible"):
        return -math.inf
    raise RuntimeError(f"wrench_capacity: Clarabel ended with status {status}")
