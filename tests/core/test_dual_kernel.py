"""Inside the exact kernel (flrs_core._dual_kernel): the certificate test
(``_is_certificate``) stops its pass over the contacts early only where the full pass
must reject (docs/design.md, "Certificate tests that stop early"); the written-out
factor and solve equal their loop forms; the bound on the first Newton step saves
iterations and changes no verdict ("A bound on the first Newton step"); a gradient
stalled at its rounding floor is answered by the kernel ("A gradient stalled at its
rounding floor")."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np

from flrs_core import _dual_kernel as kern
from flrs_core import _frame_kernel as fk
from flrs_core import _model_layout as layout
from flrs_core import exact, solve
from flrs_core.datasets import synthetic_grasps
from flrs_core.grasp import Grasp


def _verdict(model, shift, S, fscale, early):
    """The test of _is_certificate on d = S[R_DL], with the early stop or the full pass."""
    gamma, v = kern._certificate_quality(
        model, shift, S[layout.R_BS, 0], S, layout.R_Q, layout.R_DL, fscale if early else 0.0
    )
    return bool(gamma > 0.0 and v * fscale <= model[layout.O_CERT_TOL] * gamma)


def test_early_stop_gives_the_full_pass_verdict():
    """On feasible and infeasible grasps, candidates d = the true certificate (where one
    exists), perturbed by 1e-16 .. 1e-2 of it, and random ones: the verdict with the
    early stop is the full pass's on every one, with and without a cone shift, and both
    accept and reject occur."""
    d = synthetic_grasps(400, 4, seed=3, one_sided_fraction=0.5)
    rng = np.random.default_rng(4)
    accepted = rejected = 0
    for i in range(d.positions.shape[0]):
        g = Grasp(d.positions[i], d.normals[i], d.friction[i])
        Q = d.wrenches[i]
        r = solve(g, Q, method="optimal")
        model = np.array(exact.kernel_inputs(g).model)
        S = layout._work(model)
        # the kernel's frame (the model's): Q'' and the certificate d''
        c, L = model[layout.O_CX : layout.O_CX + 3], model[layout.O_L]
        S[layout.R_Q] = fk.frame_wrench(c[0], c[1], c[2], model[layout.O_LINV], *Q)[:6]
        S[layout.R_BS, 0] = 1.0
        base = rng.normal(size=6)
        if r.certificate is not None:
            base = fk.dual_to_frame(c, L, np.array(r.certificate, dtype=float))
        for scale in [0.0, *10.0 ** rng.uniform(-16, -2, size=6), 1.0]:
            cand = base + scale * np.linalg.norm(base) * rng.normal(size=6)
            for shift in (0.0, 0.05):
                for fscale in (np.linalg.norm(Q), 1e-3, 1e3):
                    S[layout.R_DL] = cand
                    early = _verdict(model, shift, S, fscale, True)
                    full = _verdict(model, shift, S, fscale, False)
                    assert early == full, (i, scale, shift, fscale)
                    accepted += full
                    rejected += not full
    assert accepted > 100 and rejected > 1000, (accepted, rejected)


def _factor_loops(S, rh, rho):
    """The loop form of _dual_kernel._factor (the same operations in the same order)."""
    A = layout.R_A
    for i in range(6):
        for j in range(i + 1):
            S[A + i, j] = S[rh + i, j]
        S[A + i, i] += rho
    w = np.zeros(6)
    for j in range(6):
        d = S[A + j, j]
        for k in range(j):
            w[k] = S[A + j, k] * S[A + k, k]  # L_jk d_k
            d -= S[A + j, k] * w[k]
        if not d > 0.0:
            return False
        S[A + j, j] = d
        r = 1.0 / d
        for i in range(j + 1, 6):
            t = S[A + i, j]
            for k in range(j):
                t -= S[A + i, k] * w[k]
            S[A + i, j] = t * r
    return True


def _solve_factored_loops(S, rb, rx):
    """The loop form of _dual_kernel._solve_factored."""
    A = layout.R_A
    for i in range(6):
        t = S[rb, i]
        for k in range(i):
            t -= S[A + i, k] * S[rx, k]
        S[rx, i] = t
    for i in range(6):
        S[rx, i] /= S[A + i, i]
    for i in range(5, -1, -1):
        t = S[rx, i]
        for k in range(i + 1, 6):
            t -= S[A + k, i] * S[rx, k]
        S[rx, i] = t


def test_the_written_out_factor_and_solve_equal_their_loop_forms_bit_for_bit():
    """_factor / _solve_factored (scalars, for registers) against the loops they unroll:
    the same pivot verdict, factor and solution bit for bit, on H + rho I with condition
    numbers up to ~1e12, and on matrices that are not positive definite."""
    rng = np.random.default_rng(7)
    rows = layout.R_A + 6
    refused = solved = 0
    for t in range(3000):
        B = rng.normal(size=(6, 6)) * 10.0 ** rng.uniform(-3, 3, size=(6, 1))
        H = B @ B.T
        if t % 5 == 0:
            H[t % 6, t % 6] = -abs(H[t % 6, t % 6]) - 1.0
        rho = 10.0 ** rng.uniform(-14, -2)
        mine, ref = np.zeros((rows, 6)), np.zeros((rows, 6))
        for S in (mine, ref):
            S[layout.R_H1 : layout.R_H1 + 6] = np.tril(H)
            S[layout.R_GPHI] = rng.normal(size=6) if S is mine else mine[layout.R_GPHI]
        ok = kern._factor(mine, layout.R_H1, rho)
        assert ok == _factor_loops(ref, layout.R_H1, rho)
        if not ok:
            refused += 1
            continue
        solved += 1
        kern._solve_factored(mine, layout.R_GPHI, layout.R_DL)
        _solve_factored_loops(ref, layout.R_GPHI, layout.R_DL)
        A = slice(layout.R_A, layout.R_A + 6)
        np.testing.assert_array_equal(np.tril(mine[A]), np.tril(ref[A]))
        np.testing.assert_array_equal(mine[layout.R_DL], ref[layout.R_DL])
    assert refused > 300 and solved > 2000, (refused, solved)


_STEP_BOUND_RUN = """
import json, math, sys
import numpy as np
from flrs_core import _dual_kernel as kern, _many_kernel as mk
from flrs_core.constants import DEFAULT_TOL
from flrs_core.datasets import synthetic_grasps
from flrs_core.exact import MAX_ITERATIONS

d = synthetic_grasps(300, 3, seed=3)
k, m = d.positions.shape[:2]
mu = np.ascontiguousarray(np.broadcast_to(d.friction, (k, m)))
out = {}
for bound in (kern.STEP_BOUND, math.inf):
    kern.STEP_BOUND = bound  # (read at run time: the kernels run as Python here)
    F = np.zeros((k, 1, m, 3))
    info = np.zeros((k, 1, 3))
    mk.optimal_rows(
        0, k, d.positions, d.normals, mu, np.ones((k, m)), np.zeros((k, m), bool),
        np.ones((k, m)), False, np.zeros((1, m)), np.full((1, m), np.inf), np.zeros((1, m)),
        d.wrenches.reshape(k, 1, 6), 0.0, MAX_ITERATIONS, DEFAULT_TOL, F, np.zeros((k, 1, m)), info,
        np.zeros((k, 1, m)),
    )
    out["bounded" if bound < math.inf else "unbounded"] = (info[:, 0].tolist(), F.tolist())
json.dump(out, sys.stdout)
"""


def test_the_step_bound_saves_newton_iterations_and_changes_no_verdict():
    """The exact kernel run as plain Python (NUMBA_DISABLE_JIT, where STEP_BOUND is read at
    run time) on 300 cold m = 3 solves, with the bound and without it: the same
    statuses, converged forces equal to the solver's tolerance, and at least 3 % fewer
    Newton iterations with it (5.7 % on these; docs/design.md, "A bound on the first
    Newton step")."""
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    run = subprocess.run(
        [sys.executable, "-c", _STEP_BOUND_RUN],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    out = json.loads(run.stdout)
    (info_b, F_b), (info_u, F_u) = out["bounded"], out["unbounded"]
    info_b, info_u = np.array(info_b), np.array(info_u)
    F_b, F_u = np.array(F_b), np.array(F_u)
    np.testing.assert_array_equal(info_b[:, 0], info_u[:, 0])
    conv = info_b[:, 0] == layout.CODE_CONVERGED
    assert conv.sum() >= 100
    scale = np.abs(F_u[conv]).max(axis=(1, 2, 3), keepdims=True)
    assert np.all(np.abs(F_b[conv] - F_u[conv]) <= 1e-7 * scale)
    assert info_b[:, 1].sum() <= 0.97 * info_u[:, 1].sum(), (info_b[:, 1].sum(), info_u[:, 1].sum())


#: Grasps of synthetic_grasps(100000, 4, seed=1) (bench_many's set) whose optimal dual is
#: 1e5-1e7 times the wrench and whose gradient stalls above ROUNDING_FLOOR's estimate
#: (1.6-28 times it): before FLOOR_PATIENCE they ran out of the budget there and went to
#: Clarabel.
_STALLED_ROWS = (61537, 64952, 76924, 77853)


def test_a_gradient_stalled_at_its_rounding_floor_is_answered_by_the_kernel():
    """Each stalled row is CONVERGED by the kernel itself (method "optimal", well inside
    the budget), its forces pass ``certify``, weak duality shows them optimal, and they
    agree with Clarabel's to 1e-6 of their size; solve_many gives the same rows bit for
    bit (docs/design.md, "A gradient stalled at its rounding floor")."""
    from flrs_core import certify, solve_many

    d = synthetic_grasps(100_000, 4, seed=1)
    rows = list(_STALLED_ROWS)
    many = solve_many(d.positions[rows], d.normals[rows], d.friction[rows], d.wrenches[rows])
    for j, i in enumerate(rows):
        g = Grasp(d.positions[i], d.normals[i], d.friction[i])
        r = solve(g, d.wrenches[i], method="optimal")
        assert r.status.value == "converged" and r.method == "optimal", (i, r.message)
        assert r.iterations < exact.MAX_ITERATIONS, (i, r.iterations)
        valid, _, _, reason = certify(g, d.wrenches[i], r.forces)
        assert valid, (i, reason)
        shown, gap = exact.optimality_gap(g, d.wrenches[i], r.forces, r.dual)
        assert shown and r.optimal_verified, (i, gap)
        c = solve(g, d.wrenches[i], method="clarabel")
        size = np.abs(c.forces).max()
        assert np.abs(r.dual).max() > 1e5 * np.linalg.norm(d.wrenches[i])  # (near-degenerate)
        assert np.abs(r.forces - c.forces).max() <= 1e-6 * size, i
        np.testing.assert_array_equal(many.forces[j], r.forces)
        assert many.method[j] == "optimal"
