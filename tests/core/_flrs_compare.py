"""FLRS's compiled kernel against the readable definition (flrs.py), step by step: the
comparison shared by the tests of plain and of bounded grasps."""

from __future__ import annotations

import numpy as np

from flrs_core import Status, solve
from flrs_core import flrs as F


def compare_with_reference(grasp, Q, **opts):
    """Solve with ``history=True`` and assert every step equals ``reference_iteration``'s;
    returns ``(result, reference)``."""
    ref = F.reference_iteration(grasp, Q, **opts)
    r = solve(grasp, Q, method="flrs", history=True, **opts)
    h = r.history
    assert r.iterations == ref["iterations"]
    assert h["controlling"].tolist() == ref["controlling"].tolist()
    assert h["extrapolated"].tolist() == ref["extrapolated"].tolist()
    scale = max(1.0, np.abs(ref["forces"]).max())
    np.testing.assert_allclose(h["forces"], ref["forces"], rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(h["errors"], ref["errors"], rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(h["weights"], ref["weights"], rtol=0, atol=1e-10)
    np.testing.assert_allclose(h["steps"], ref["steps"], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(h["c_max"], ref["c_max"], rtol=1e-9, atol=1e-12)
    expected_status = {
        "converged": Status.CONVERGED,
        "max_iterations": Status.NOT_CONVERGED,
        "no_error_reduction": Status.NOT_CONVERGED,
        "no_controlling_contact": Status.NOT_CONVERGED,
    }[ref["reason"]]
    assert r.status is expected_status, (r.message, ref["reason"])
    np.testing.assert_allclose(r.forces, ref["forces"][-1], atol=1e-10 * scale)
    return r, ref
