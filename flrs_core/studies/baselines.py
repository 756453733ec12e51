"""The methods FLRS is compared with: Nakamura by SQP, Yoshikawa-Nagai, peer solvers.

* :class:`NakamuraSQP` -- the seed's "practical Nakamura" (section 7.2): minimize
  ``h(y) = F^T F`` (eq. 2.36) over the internal-force coordinates ``y`` of
  ``F = W# Q + A y`` (eq. 2.24, ``A = null(W)`` as ``main_fnl`` builds it) subject to the
  friction constraints (eqs. 2.32-2.34), ``g_i = f_i^T B_i f_i <= 0`` with
  ``B_i = beta_i^2 E3 - e_Ni e_Ni^T`` and ``-e_Ni^T f_i <= 0``, on the cone shifted
  inward by ``dX`` along the normal (``f_i - dX n_i`` in place of ``f_i``).
  ``scipy.optimize.minimize(method="SLSQP")`` stands in for MATLAB's ``CONSTR``.  Two
  departures, both measured (docs/studies.md): the cones are written as eq. (2.32),
  ``e_Ni . g_i >= beta_i ||g_i||`` (SLSQP fails on the quadratic form of eq. 2.34 for a
  third of the seed's wrenches; ``form="quadratic"`` keeps it available), and the
  gradients are analytic (the seed used ``CONSTR``'s finite differences,
  ``gradients="numeric"``; the seed reports no difference in the solutions).
* Yoshikawa-Nagai (seed section 2.2.3, eqs. 2.53-2.59): grasping forces
  ``F_g = B_g h_g`` along the lines between the contacts (eq. 2.54), manipulating forces
  ``F_m = B_m h_m`` with ``h_m = (W B_m)^-1 Q`` (eqs. 2.55-2.59, the 0/1 parameters
  ``k_i`` chosen so that ``h_m1..3 >= 0``).  :func:`yoshikawa_forces` then finds the
  grasping parameters by SQP: minimize ``||F||`` subject to the friction cones and
  ``h_g >= 0`` (grasping forces squeeze; they must not act against the manipulating
  forces).  Three contacts only, as in the seed's study.
  :func:`yoshikawa_two_contact_seed` evaluates the seed's worked two-contact example
  (eqs. 2.60-2.66) literally.
* Peers for ``benchmarks/bench_peers.py``: :class:`QocoSolver` (the same SOCP handed to
  QOCO) and :class:`PyramidDAQP` (the friction cone replaced by an inscribed
  k-sided pyramid, a QP solved by DAQP).

Units: forces [N], positions [m], wrench (force [N], moment [N m]), object frame.
"""

from __future__ import annotations

import itertools
import math
import warnings
from typing import NamedTuple

import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.sparse as sp

from ..grasp import Grasp, grasp_matrix

__all__ = [
    "SQPResult",
    "NakamuraSQP",
    "nakamura_sqp",
    "friction_quadratic_forms",
    "yoshikawa_grasping_basis",
    "yoshikawa_manipulating_basis",
    "yoshikawa_manipulating_forces",
    "YoshikawaSQP",
    "yoshikawa_forces",
    "yoshikawa_two_contact_seed",
    "yoshikawa_two_contact_consistent",
    "QocoSolver",
    "PyramidDAQP",
    "pyramid_rows",
]


class SQPResult(NamedTuple):
    """Outcome of an SLSQP solve.

    forces (m, 3) [N]; norm ||F|| [N]; iterations (SLSQP major iterations);
    evaluations (objective evaluations, finite differences included); success (SLSQP's
    own flag); admissible (every contact inside the *true* friction cone, margin >= -1e-9
    N); min_margin [N] (smallest true-cone margin); message.
    """

    forces: np.ndarray
    norm: float
    iterations: int
    evaluations: int
    success: bool
    admissible: bool
    min_margin: float
    message: str


def friction_quadratic_forms(grasp: Grasp) -> np.ndarray:
    """``B_i = beta_i^2 E3 - e_Ni e_Ni^T`` (m, 3, 3), ``beta_i = 1/sqrt(1 + mu_i^2)`` (eq. 2.34)."""
    beta2 = 1.0 / (1.0 + grasp.friction**2)
    n = grasp.normals
    return beta2[:, None, None] * np.eye(3)[None] - n[:, :, None] * n[:, None, :]


def _true_margins(grasp: Grasp, F: np.ndarray) -> np.ndarray:
    fn = np.einsum("ij,ij->i", F, grasp.normals)
    ft = F - fn[:, None] * grasp.normals
    return grasp.friction * fn - np.linalg.norm(ft, axis=1)


class _ConeSQP:
    """SLSQP over ``F = F0(Q) + A y`` with shifted friction-cone constraints.

    Subclasses define the particular solution ``F0(Q)`` and the basis ``A`` (3m, b).
    With ``g_i = f_i - dX n_i`` (the cone shifted inward by dX), the constraints for
    SLSQP's ``c(y) >= 0`` are

    * ``form="cone"`` (default): eq. (2.32), ``e_Ni . g_i - beta_i ||g_i|| >= 0``, one
      convex constraint per contact;
    * ``form="quadratic"``: eq. (2.34) as the seed wrote it for ``CONSTR``,
      ``-(g_i^T B_i g_i) >= 0`` and ``e_Ni . g_i >= 0``.  The quadratic form describes
      the double cone (non-convex) and its gradient vanishes at the apex; SLSQP started
      at ``ones(b)/b`` ends outside the cone or far from the optimum on a third of the
      seed's planar wrenches (see docs/studies.md), so it is offered only for comparison.

    Extra linear constraints ``y >= 0`` when ``nonnegative``.
    """

    #: The cone shift dX [N] when none is given (each problem has the seed's).
    DEFAULT_SHIFT = 0.0
    #: True: the extra constraints ``y >= 0``.
    NONNEGATIVE = False

    def basis(self, grasp: Grasp) -> np.ndarray:
        """The basis ``A`` (3m, b) of the problem for ``grasp``."""
        raise NotImplementedError

    def __init__(
        self,
        grasp: Grasp,
        cone_shift: float | None = None,
        *,
        gradients: str = "analytic",
        ftol: float = 1e-10,
        maxiter: int = 200,
        form: str = "cone",
    ):
        if cone_shift is None:
            cone_shift = self.DEFAULT_SHIFT
        nonnegative = self.NONNEGATIVE
        A = self.basis(grasp)
        if gradients not in ("numeric", "analytic"):
            raise ValueError(f"gradients must be 'numeric' or 'analytic', got {gradients!r}")
        if form not in ("cone", "quadratic"):
            raise ValueError(f"form must be 'cone' or 'quadratic', got {form!r}")
        self.grasp = grasp
        self.m = grasp.m
        self.A = np.ascontiguousarray(A)
        self.b = self.A.shape[1]
        self.Ai = self.A.reshape(self.m, 3, self.b)
        self.B = friction_quadratic_forms(grasp)
        self.beta = 1.0 / np.sqrt(1.0 + grasp.friction**2)
        self.n = grasp.normals
        self.shift = float(cone_shift)
        self.nonnegative = nonnegative
        self.analytic = gradients == "analytic"
        self.form = form
        self.ftol = ftol
        self.maxiter = maxiter
        self.y0 = np.ones(self.b) / self.b  # main_fnl: x_old = ones(b,1)/b

    # F(y) and the constraints --------------------------------------------------------
    def _forces(self, F0, y):
        return (F0 + self.A @ y).reshape(self.m, 3)

    def _cone_values(self, G):
        if self.form == "cone":
            return np.einsum("ij,ij->i", G, self.n) - self.beta * np.linalg.norm(G, axis=1)
        q = np.einsum("ij,ijk,ik->i", G, self.B, G)
        return np.concatenate((-q, np.einsum("ij,ij->i", G, self.n)))

    def _cone_jacobian(self, G):
        if self.form == "cone":
            nr = np.maximum(np.linalg.norm(G, axis=1), 1e-300)
            u = self.n - (self.beta / nr)[:, None] * G
            return np.einsum("ij,ijb->ib", u, self.Ai)
        BG = np.einsum("ijk,ik->ij", self.B, G)
        return np.vstack(
            (-2.0 * np.einsum("ij,ijb->ib", BG, self.Ai), np.einsum("ij,ijb->ib", self.n, self.Ai))
        )

    def _constraints(self, F0):
        def fun(y):
            c = self._cone_values(self._forces(F0, y) - self.shift * self.n)
            return np.concatenate((c, y)) if self.nonnegative else c

        def jac(y):
            J = self._cone_jacobian(self._forces(F0, y) - self.shift * self.n)
            return np.vstack((J, np.eye(self.b))) if self.nonnegative else J

        con = {"type": "ineq", "fun": fun}
        if self.analytic:
            con["jac"] = jac
        return con

    def _solve(self, F0, y0=None) -> SQPResult:
        F0 = np.asarray(F0, dtype=float).reshape(-1)
        A = self.A

        def h(y):
            F = F0 + A @ y
            return float(F @ F)

        def dh(y):
            return 2.0 * (A.T @ (F0 + A @ y))

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            res = scipy.optimize.minimize(
                h,
                self.y0 if y0 is None else y0,
                jac=dh if self.analytic else None,
                method="SLSQP",
                constraints=[self._constraints(F0)],
                options={"ftol": self.ftol, "maxiter": self.maxiter},
            )
        F = self._forces(F0, res.x)
        margins = _true_margins(self.grasp, F)
        mmin = float(margins.min())
        return SQPResult(
            F,
            float(np.linalg.norm(F)),
            int(res.nit),
            int(res.nfev),
            bool(res.success),
            bool(mmin >= -1e-9),
            mmin,
            str(res.message),
        )


class NakamuraSQP(_ConeSQP):
    """Nakamura's minimum-norm problem (eqs. 2.30-2.39) by SLSQP, set up once per grasp.

    Parameters
    ----------
    grasp : Grasp
    cone_shift : float [N], dX of the "practical Nakamura" (default 0.05; 0 is the seed's
        "theoretical" CONSTR solution).
    gradients : "analytic" (default) or "numeric" (finite differences, as the seed's
        CONSTR runs; about 10 times slower and often stopped by ``maxiter``).
    ftol : SLSQP's objective tolerance (default 1e-10, tight enough to agree with the
        exact cone optimum to ~1e-6 N).
    maxiter : SLSQP iteration cap.
    form : "cone" (eq. 2.32, default) or "quadratic" (eq. 2.34), see :class:`_ConeSQP`.

    >>> from flrs_core import SEED_GRASPS
    >>> r = NakamuraSQP(SEED_GRASPS[3]).solve(np.array([0.0, 1.0, 0, 0, 0, 0]))
    >>> r.admissible
    True
    """

    DEFAULT_SHIFT = 0.05

    def basis(self, grasp: Grasp) -> np.ndarray:
        """The null space of W (eq. 2.15): the internal forces."""
        return scipy.linalg.null_space(grasp.grasp_matrix)

    def solve(self, wrench, y0=None) -> SQPResult:
        """Forces for ``wrench`` (6,); ``y0`` the start (default ``ones(b)/b`` as main_fnl)."""
        return self._solve(self.grasp.pinv @ np.asarray(wrench, dtype=float), y0)


def nakamura_sqp(grasp: Grasp, wrench, cone_shift: float = 0.05, **kwargs) -> SQPResult:
    """One-shot :class:`NakamuraSQP` solve (builds the null-space basis each call)."""
    return NakamuraSQP(grasp, cone_shift, **kwargs).solve(wrench)


# --------------------------------------------------------------------------------------
# Yoshikawa-Nagai, seed section 2.2.3
# --------------------------------------------------------------------------------------
def _unit(v):
    return v / np.linalg.norm(v)


def yoshikawa_grasping_basis(grasp: Grasp) -> np.ndarray:
    """``B_g`` (9, 3) of eq. (2.54) for three contacts.

    Column 1 squeezes contacts 2 and 3 (``e_23`` at 2, ``e_32`` at 3), column 2 contacts
    1 and 3, column 3 contacts 1 and 2; ``e_ij`` is the unit vector from p_i to p_j.
    """
    if grasp.m != 3:
        raise ValueError(f"Yoshikawa-Nagai is implemented for three contacts, got m={grasp.m}")
    e = grasp.internal_directions
    Bg = np.zeros((9, 3))
    for col, (i, j) in enumerate(((1, 2), (0, 2), (0, 1))):
        Bg[3 * i : 3 * i + 3, col] = e[i, j]
        Bg[3 * j : 3 * j + 3, col] = e[j, i]
    return Bg


def yoshikawa_manipulating_basis(grasp: Grasp, k) -> np.ndarray:
    """``B_m`` (9, 6) of eq. (2.55) for the 0/1 parameters ``k = (k1, k2, k3)``.

    ``ebar_i0 = e_i(i+1) x e_i(i+2) / ||.||`` (eq. 2.56, normal of the contact plane),
    ``ebar_i(i+1) = e_i(i+2) x ebar_i0`` (2.57), ``ebar_i(i+2) = ebar_i0 x e_i(i+1)`` (2.58),
    indices cyclic: each in-plane manipulating direction at contact i is orthogonal to
    the grasping direction towards the other partner.
    """
    if grasp.m != 3:
        raise ValueError(f"Yoshikawa-Nagai is implemented for three contacts, got m={grasp.m}")
    e = grasp.internal_directions
    eb0, ebar = {}, {}
    for i in range(3):
        a, b = (i + 1) % 3, (i + 2) % 3
        eb0[i] = _unit(np.cross(e[i, a], e[i, b]))
        ebar[i, a] = np.cross(e[i, b], eb0[i])
        ebar[i, b] = np.cross(eb0[i], e[i, a])
    k1, k2, k3 = k
    Bm = np.zeros((9, 6))
    Bm[3:6, 0], Bm[6:9, 0] = k1 * ebar[1, 2], (1 - k1) * ebar[2, 1]
    Bm[0:3, 1], Bm[6:9, 1] = (1 - k2) * ebar[0, 2], k2 * ebar[2, 0]
    Bm[0:3, 2], Bm[3:6, 2] = k3 * ebar[0, 1], (1 - k3) * ebar[1, 0]
    for i in range(3):
        Bm[3 * i : 3 * i + 3, 3 + i] = eb0[i]
    return Bm


def yoshikawa_manipulating_forces(grasp: Grasp, wrench):
    """``F_m = B_m h_m``, ``h_m = (W B_m)^-1 Q`` (eq. 2.59), k chosen for ``h_m1..3 >= 0``.

    All eight ``k`` in {0, 1}^3 are tried in order; the first whose in-plane parameters
    are all non-negative wins, else the one with the largest smallest parameter.

    Returns ``(F_m (9,), h_m (6,), k)``.
    """
    Q = np.asarray(wrench, dtype=float)
    W = grasp.grasp_matrix
    best = None
    for k in itertools.product((0, 1), repeat=3):
        Bm = yoshikawa_manipulating_basis(grasp, k)
        try:
            hm = np.linalg.solve(W @ Bm, Q)
        except np.linalg.LinAlgError:
            continue
        score = float(hm[:3].min())
        if score >= -1e-12:
            return Bm @ hm, hm, k
        if best is None or score > best[0]:
            best = (score, Bm @ hm, hm, k)
    if best is None:
        raise ValueError("W B_m is singular for every k: the contacts are collinear")
    return best[1], best[2], best[3]


class YoshikawaSQP(_ConeSQP):
    """Yoshikawa-Nagai contact forces for three contacts (section 2.2.3), by SLSQP.

    ``F = F_m + B_g h_g``: minimize ``||F||^2`` over the grasping parameters ``h_g >= 0``
    subject to the friction cones shifted by ``cone_shift`` (the seed solved this with
    ``CONSTR`` and the same tolerances as its Nakamura runs).
    """

    NONNEGATIVE = True

    def basis(self, grasp: Grasp) -> np.ndarray:
        """The grasping forces' basis B_g (:func:`yoshikawa_grasping_basis`)."""
        return yoshikawa_grasping_basis(grasp)

    def solve(self, wrench) -> SQPResult:
        Fm, _, _ = yoshikawa_manipulating_forces(self.grasp, wrench)
        return self._solve(Fm)


def yoshikawa_forces(grasp: Grasp, wrench, cone_shift: float = 0.0, **kwargs) -> SQPResult:
    """One-shot :class:`YoshikawaSQP` solve."""
    return YoshikawaSQP(grasp, cone_shift, **kwargs).solve(wrench)


def _two_contact_example(mu):
    """Planar data of the seed's two-contact example (eqs. 2.40-2.42, 2.60-2.63)."""
    W = np.array([[1.0, 0, 1, 0], [0, 1, 0, 1], [0, 1, 0, -1]])  # (fx, fy, mz), p = (+-1, 0)
    Bg = np.array([-1.0, 0, 1, 0])  # eq. 2.60
    e12, e21 = np.array([-1.0, 0]), np.array([1.0, 0])
    e10, e20 = np.array([0.0, -1]), np.array([0.0, 1])  # eq. 2.61
    k1 = -1.0  # the seed's choice
    Bm = np.zeros((4, 3))
    Bm[0:2, 0], Bm[2:4, 0] = k1 * e12, (1 - k1) * e21  # eq. 2.62
    Bm[0:2, 1], Bm[2:4, 2] = e10, e20
    Q = np.array([1.0, 1.0, 0.0])  # eq. 2.41
    hm = np.linalg.solve(W @ Bm, Q)  # eq. 2.63
    return W, Bg, Bm, hm, Bm @ hm, 1.0 / (1.0 + mu * mu)


def yoshikawa_two_contact_seed(mu: float = 0.4):
    """The seed's two-contact Yoshikawa example evaluated as printed (eqs. 2.60-2.66).

    Contacts at (+-1, 0), inward normals, ``mu`` = 0.4, planar ``Q = (1, 1, 0)``.
    ``k1 = -1`` (eq. 2.62), ``h_m = (W B_m)^-1 Q = (1/3, -1/2, 1/2)`` (eq. 2.63), ``F_m``
    (eq. 2.64), and the grasp parameter from eq. (2.65) as printed::

        h_g = F_m2x + sqrt(F_m2x^2 - 4 F_m1x^2 F_m1y^2 beta^2 / (beta^2 - 1))

    giving ``h_g = 1.7338`` and ``F = (-1.4, 0.5, 2.4, 0.5)`` (eq. 2.66).

    Note: eq. (2.65) does not follow from the seed's own constraint: with ``h_g = 1.7338``
    contact 1 is *inside* its cone (|f_t|/f_n = 0.357 < 0.4), so F is not the minimum over
    the line ``F_m + B_g h_g``; see :func:`yoshikawa_two_contact_consistent`.

    Returns ``dict(h_m, F_m, h_g, forces)``, forces as (fx1, fy1, fx2, fy2) [N].
    """
    _, Bg, _, hm, Fm, beta2 = _two_contact_example(mu)
    hg = Fm[2] + math.sqrt(Fm[2] ** 2 - 4.0 * Fm[0] ** 2 * Fm[1] ** 2 * beta2 / (beta2 - 1.0))
    return {"h_m": hm, "F_m": Fm, "h_g": hg, "forces": Fm + Bg * hg}


def yoshikawa_two_contact_consistent(mu: float = 0.4):
    """The same example with the constraint solved exactly (the analogue of eqs. 2.48-2.50).

    The minimum of ``||F_m + B_g h_g||`` has contact 1 on its cone:
    ``|f_1y| = mu (h_g - F_m1x)``, so ``h_g = F_m1x + |F_m1y| / mu = 1.5833`` and
    ``F = (-1.25, 0.5, 2.25, 0.5)``, Nakamura's optimum (eq. 2.52): with two contacts the
    grasping force spans the whole null space, so the two methods must agree.
    """
    _, Bg, _, hm, Fm, _ = _two_contact_example(mu)
    hg = Fm[0] + abs(Fm[1]) / mu
    return {"h_m": hm, "F_m": Fm, "h_g": hg, "forces": Fm + Bg * hg}


# --------------------------------------------------------------------------------------
# Peers
# --------------------------------------------------------------------------------------
class QocoSolver:
    """Nakamura's problem as an SOCP for QOCO, set up once per grasp.

    ``min 1/2 F^T F  s.t.  W F = Q,  (mu_i n_i.f_i, t1_i.f_i, t2_i.f_i) in SOC_3`` for
    every contact (QOCO's form ``h - G x in C`` with ``h = 0``, ``G`` the negated rows).
    :meth:`solve` changes only ``b = Q`` (``update_vector_data``).
    """

    def __init__(self, grasp: Grasp, **settings):
        import qoco

        m = grasp.m
        n = 3 * m
        G = np.zeros((n, n))
        for i in range(m):
            T = grasp.frames[i]
            G[3 * i, 3 * i : 3 * i + 3] = -grasp.friction[i] * T[:, 0]
            G[3 * i + 1, 3 * i : 3 * i + 3] = -T[:, 1]
            G[3 * i + 2, 3 * i : 3 * i + 3] = -T[:, 2]
        opts = {"verbose": 0, "abstol": 1e-9, "reltol": 1e-9}
        opts.update(settings)
        self.m = m
        self.solver = qoco.QOCO()
        self.solver.setup(
            n,
            n,
            6,
            sp.identity(n, format="csc"),
            np.zeros(n),
            sp.csc_matrix(grasp_matrix(grasp.positions)),
            np.zeros(6),
            sp.csc_matrix(G),
            np.zeros(n),
            0,
            m,
            np.full(m, 3),
            **opts,
        )

    def solve(self, wrench):
        """Returns ``(forces (m, 3), status str, iterations)``."""
        self.solver.update_vector_data(b=np.asarray(wrench, dtype=float))
        r = self.solver.solve()
        return np.asarray(r.x).reshape(self.m, 3), r.status, int(r.iters)


def pyramid_rows(grasp: Grasp, sides: int) -> np.ndarray:
    """Rows ``a`` (m*sides, 3m) of the inscribed friction pyramid ``a . F <= 0``.

    Face j of contact i: ``d_j . f_i - mu_i cos(pi/sides) n_i . f_i <= 0`` with
    ``d_j = cos(phi_j) t1 + sin(phi_j) t2``, ``phi_j = 2 pi (j + 1/2) / sides``: the
    edges lie on the true cone, so the pyramid is inside it.
    """
    m = grasp.m
    rows = np.zeros((m * sides, 3 * m))
    c = math.cos(math.pi / sides)
    for i in range(m):
        T = grasp.frames[i]
        for j in range(sides):
            phi = 2.0 * math.pi * (j + 0.5) / sides
            d = math.cos(phi) * T[:, 1] + math.sin(phi) * T[:, 2]
            rows[i * sides + j, 3 * i : 3 * i + 3] = d - grasp.friction[i] * c * T[:, 0]
    return rows


class PyramidDAQP:
    """Minimum-norm forces with the friction cone replaced by an inscribed pyramid (DAQP).

    ``min 1/2 F^T F  s.t.  W F = Q  (6 equality rows),  pyramid_rows(grasp, sides) F <= 0``.
    A :class:`daqp.Model` is set up once; :meth:`solve` updates the equality bounds and
    resets the working set (a cold start per solve, like every other solver timed).
    The answer is admissible for the true cone and its norm is >= the cone optimum.
    """

    def __init__(self, grasp: Grasp, sides: int = 4):
        import daqp

        self.m = grasp.m
        self.sides = sides
        W = grasp_matrix(grasp.positions)
        P = pyramid_rows(grasp, sides)
        self.A = np.ascontiguousarray(np.vstack((W, P)))
        self.n_ineq = P.shape[0]
        self.H = np.eye(3 * grasp.m)
        self.f = np.zeros(3 * grasp.m)
        self.sense = np.concatenate((np.full(6, 5), np.zeros(self.n_ineq))).astype(np.int32)
        self.upper = np.zeros(6 + self.n_ineq)
        self.lower = np.concatenate((np.zeros(6), np.full(self.n_ineq, -1e30)))
        self.model = daqp.Model()
        self.model.setup(self.H, self.f, self.A, self.upper, self.lower, self.sense)

    def solve(self, wrench):
        """Returns ``(forces (m, 3), exitflag, iterations)`` (exitflag 1 = optimal)."""
        Q = np.asarray(wrench, dtype=float)
        self.upper[:6] = Q
        self.lower[:6] = Q
        # cold start: reset the working set (sense 0 for every inequality), so that a
        # repeated wrench does not time DAQP's warm start from its previous answer
        self.model.update(bupper=self.upper, blower=self.lower, sense=self.sense)
        x, _, flag, info = self.model.solve()
        return np.asarray(x).reshape(self.m, 3), int(flag), int(info.get("iterations", -1))
