"""The exact kernel's certificate test (flrs_core._dual_kernel._is_certificate) stops its
pass over the contacts early only where the full pass must reject (docs/design.md,
"Certificate tests that stop early")."""

from __future__ import annotations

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
