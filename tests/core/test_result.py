"""BatchResult behaves as a named tuple whatever the batch length."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

from flrs_core import SEED_GRASPS, solve_batch
from flrs_core.result import BatchResult

N_FIELDS = len(BatchResult._fields)


@pytest.mark.parametrize("method", ["flrs", "optimal"])
@pytest.mark.parametrize("k", [0, 1, 5, N_FIELDS, N_FIELDS + 1])
def test_batch_replace_any_length(method, k):
    rng = np.random.default_rng(k)
    b = solve_batch(SEED_GRASPS[3], rng.uniform(-1, 1, (k, 6)), method=method)
    assert len(b) == k  # len stays the number of wrenches
    c = b._replace(requested_method="auto")
    assert type(c) is BatchResult and len(c) == k
    assert c.requested_method == "auto" and b.requested_method == method
    assert c.forces is b.forces and c.messages is b.messages
    assert c._fields == b._fields and tuple.__len__(c) == N_FIELDS
    for other in (pickle.loads(pickle.dumps(b)), copy.deepcopy(b)):
        assert type(other) is BatchResult and len(other) == k
        np.testing.assert_array_equal(other.forces, b.forces)


def test_batch_make_still_checks_field_count():
    b = solve_batch(SEED_GRASPS[3], np.eye(6)[:2])
    assert BatchResult._make(list(b)).requested_method == b.requested_method
    with pytest.raises(TypeError, match=f"Expected {N_FIELDS} arguments, got 2"):
        BatchResult._make(list(b)[:2])
    with pytest.raises(ValueError, match="no_such_field"):
        b._replace(no_such_field=1)


@pytest.mark.parametrize("method", ["flrs", "optimal", "clarabel"])
def test_a_solve_result_names_every_field_whichever_solver_built_it(method):
    """The exact kernel builds its results from the leading fields only (a shorter
    tuple); ``_asdict`` and ``_replace`` still give every field, with the defaults of
    the trailing ones (torques None, capacity NaN), as a result built in full does."""
    from flrs_core import solve
    from flrs_core.result import SolveResult

    r = solve(SEED_GRASPS[3], np.array([0.0, -1.0, 0, 0, 0, 0]), method=method)
    d = r._asdict()
    assert list(d) == list(SolveResult._fields)
    assert d["tau"] is None and np.isnan(d["capacity"])
    assert all(d[f] is getattr(r, f) for f in SolveResult._fields if f != "capacity")
    full = r._replace(message="x")
    assert tuple.__len__(full) == len(SolveResult._fields) and full.message == "x"
    assert pickle.loads(pickle.dumps(r))._asdict().keys() == d.keys()
