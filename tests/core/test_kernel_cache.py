"""Compiled kernels: where they are cached, and that nothing compiles after warmup().

Each check runs in a child process, so that what this test session compiled or loaded
before cannot hide a compile.  The children share this session's cache folder (warmed
here first), so that they load instead of compiling.
"""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import subprocess
import sys
import textwrap

import pytest

import flrs_core
from flrs_core import _numba_cache

PACKAGE = pathlib.Path(flrs_core.__file__).resolve().parent


def _child(code: str, *, cwd=None, env=None, timeout=600) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        cwd=cwd,
        env={**os.environ, **(env or {})},
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module", autouse=True)
def _warm_cache():
    flrs_core.warmup()


PROBE = """
import itertools, json
import numpy as np
import flrs_core
from flrs_core import _numba_cache as c

flrs_core.warmup()
snap = {id(d): set(d.overloads) for d in c.dispatchers()}
added = []

def check(label):
    global snap
    for d in c.dispatchers():
        for sig in set(d.overloads) - snap.get(id(d), set()):
            added.append(f"{label}: {d.py_func.__name__}{sig}")
    snap = {id(d): set(d.overloads) for d in c.dispatchers()}

def layouts(a):
    a = np.asarray(a, dtype=np.float64)
    ro = a.copy()
    ro.setflags(write=False)
    wide = np.zeros(a.shape + (2,))
    wide[..., 0] = a
    out = {"list": a.tolist(), "f64": a.copy(), "read-only": ro, "strided": wide[..., 0],
           "f32": a.astype(np.float32), "fortran": np.asfortranarray(a)}
    if np.all(a == np.rint(a)):
        out["int"] = np.rint(a).astype(np.int64)
    return out

P = [[1.0, 0, 0], [0, -1.0, 0], [-1.0, 0, 0]]
N = [[-1.0, 0, 0], [0, 1.0, 0], [1.0, 0, 0]]
Q = [1.0, 0.5, 0, 0, 0, 0]
for (kp, p), (kn, n) in itertools.product(layouts(P).items(), layouts(N).items()):
    flrs_core.Grasp(p, n, 0.4)
    check(f"Grasp({kp}, {kn})")
for kf, f in layouts([0.4, 0.5, 0.6]).items():
    flrs_core.Grasp(P, N, f)
    flrs_core.Grasp(P, N, 0.4, engagement=f)
    check(f"friction/engagement {kf}")
g = flrs_core.Grasp(P, N, 0.4)
for kq, q in layouts(Q).items():
    for method in ("flrs", "optimal", "auto"):
        flrs_core.solve(g, q, method=method)
        check(f"solve {method} {kq}")
    flrs_core.solve(g, q, history=True)
    check(f"solve flrs history {kq}")
for kq, q in layouts([Q, Q]).items():
    for method in ("flrs", "optimal", "auto"):
        flrs_core.solve_batch(g, q, method=method)
        check(f"solve_batch {method} {kq}")
r = flrs_core.solve(g, Q, method="optimal")
for kd, d in layouts(r.dual).items():
    flrs_core.solve(g, Q, method="optimal", warm_start=d)
    check(f"warm_start {kd}")
for kw, w in layouts([1.0, 2.0, 3.0]).items():
    flrs_core.solve(g, Q, method="optimal", weights=w)
    check(f"weights {kw}")
flrs_core.solve(g, Q, method="optimal", cone_shift=0.1)
check("cone_shift")
for kf, F in layouts(r.forces).items():
    flrs_core.certify(g, Q, F)
    check(f"certify {kf}")
g2 = flrs_core.Grasp(P, N, 0.4, bidirectional=[True, False, False])
flrs_core.solve(g2, Q)
flrs_core.solve(g2, Q, method="optimal")
check("bidirectional")
for m in (3, 4, 5):
    flrs_core.solve(flrs_core.SEED_GRASPS[m], Q)
    flrs_core.solve(flrs_core.SEED_GRASPS[m], Q, method="optimal")
    check(f"seed sphere {m}")
gc = flrs_core.Grasp(P, N, 0.4, max_normal_force=2.0)
for kq, q in layouts(Q).items():
    flrs_core.wrench_capacity(gc, q)
    check(f"wrench_capacity {kq}")
print(json.dumps({"added": added, "counts": c.kernel_counts()}))
"""


def test_nothing_compiles_or_loads_after_warmup_whatever_the_input_layout():
    out = _child(PROBE)
    assert out["added"] == []
    assert out["counts"][2] == 0, "the child compiled: the session cache was not warm"


def test_import_compiles_nothing():
    out = _child("""
        import json
        import flrs_core, flrs_core.api
        from flrs_core import _numba_cache as c
        print(json.dumps(c.kernel_counts()))
        """)
    assert out == [0, 0, 0]


def test_a_copy_of_the_package_elsewhere_loads_the_same_compiled_kernels(tmp_path):
    """The cache folder depends on the source, not on where it is installed (a colcon
    or pip install is a copy at another path)."""
    shutil.copytree(
        PACKAGE, tmp_path / "flrs_core", ignore=shutil.ignore_patterns("__pycache__", "studies")
    )
    out = _child(
        """
        import json
        import flrs_core
        from flrs_core import _numba_cache as c
        assert flrs_core.__file__.startswith(%r), flrs_core.__file__
        flrs_core.warmup()
        print(json.dumps({"dir": str(flrs_core.kernel_cache_dir()), "counts": c.kernel_counts()}))
        """
        % str(tmp_path),
        cwd=tmp_path,
        env={"PYTHONPATH": str(tmp_path)},
    )
    assert out["dir"] == str(_numba_cache.cache_dir())
    _, loaded, compiled = out["counts"]
    assert compiled == 0 and loaded > 0


def _import_in_flrs_kernel(pkg, line: str):
    """Add the import ``line`` to the copy's _flrs_kernel.py, after numba's; returns it."""
    kernel = pkg / "_flrs_kernel.py"
    kernel.write_text(
        kernel.read_text(encoding="utf-8").replace(
            "from numba import njit\n", "from numba import njit\n" + line, 1
        ),
        encoding="utf-8",
    )
    return kernel


def test_a_changed_source_file_gets_a_cache_folder_of_its_own(tmp_path):
    shutil.copytree(PACKAGE, tmp_path / "pkg", ignore=shutil.ignore_patterns("__pycache__"))
    assert _numba_cache.source_hash(tmp_path / "pkg") == _numba_cache.SOURCE_HASH
    with open(tmp_path / "pkg" / "api.py", "a", encoding="utf-8") as fh:
        fh.write("\n# a file no kernel imports\n")
    assert _numba_cache.source_hash(tmp_path / "pkg") == _numba_cache.SOURCE_HASH
    (tmp_path / "pkg" / "_tolerances.py").write_text("LIMIT = 1.0\n", encoding="utf-8")
    kernel = _import_in_flrs_kernel(tmp_path / "pkg", "from ._tolerances import LIMIT\n")
    sources = _numba_cache.kernel_sources(tmp_path / "pkg")
    assert kernel in sources and tmp_path / "pkg" / "_tolerances.py" in sources
    changed = _numba_cache.source_hash(tmp_path / "pkg")
    assert changed != _numba_cache.SOURCE_HASH
    (tmp_path / "pkg" / "_tolerances.py").write_text("LIMIT = 2.0\n", encoding="utf-8")
    assert _numba_cache.source_hash(tmp_path / "pkg") not in (changed, _numba_cache.SOURCE_HASH)


def test_cache_root_follows_the_documented_order(monkeypatch, tmp_path):
    for name in ("FLRS_CACHE_DIR", "NUMBA_CACHE_DIR", "XDG_CACHE_HOME"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert _numba_cache.cache_root() == tmp_path / "home" / ".cache" / "flrs"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert _numba_cache.cache_root() == tmp_path / "xdg" / "flrs"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))
    assert _numba_cache.cache_root() == tmp_path / "numba"
    monkeypatch.setenv("FLRS_CACHE_DIR", str(tmp_path / "flrs"))
    assert _numba_cache.cache_root() == tmp_path / "flrs"
    assert _numba_cache.cache_dir() == tmp_path / "flrs" / f"kernels-{_numba_cache.SOURCE_HASH}"


def test_flrs_compile_says_what_it_did():
    out = subprocess.run(
        [sys.executable, "-m", "flrs_core.compile"], capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr
    assert "kernels ready in" in out.stdout and str(_numba_cache.cache_dir()) in out.stdout


def test_a_parenthesized_import_of_a_kernel_module_is_followed(tmp_path):
    """``from .x import (a, b)`` over several lines (ruff's form of a long import) counts
    like the one-line form: a change in x gives a new cache folder."""
    shutil.copytree(PACKAGE, tmp_path / "pkg", ignore=shutil.ignore_patterns("__pycache__"))
    (tmp_path / "pkg" / "_tolerances.py").write_text("LIMIT = 1.0\n", encoding="utf-8")
    _import_in_flrs_kernel(
        tmp_path / "pkg", "from ._tolerances import (  # a comment\n    LIMIT,\n)\n"
    )
    assert tmp_path / "pkg" / "_tolerances.py" in _numba_cache.kernel_sources(tmp_path / "pkg")
    before = _numba_cache.source_hash(tmp_path / "pkg")
    (tmp_path / "pkg" / "_tolerances.py").write_text("LIMIT = 2.0\n", encoding="utf-8")
    assert _numba_cache.source_hash(tmp_path / "pkg") != before
