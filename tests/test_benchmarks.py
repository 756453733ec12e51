"""The benchmark and soak scripts still run and print their tables (smoke test).

They are measurements, not tests of speed: nothing here asserts a floor. What would
break: an API change that leaves a script behind, or a soak that finds an invalid result
claimed valid (soak_core exits 1 then).
"""

import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _run(script, *args, timeout=240):
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / script), *args], cwd=ROOT,
                         capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    return out.stdout


@pytest.mark.timeout(300)
def test_bench_flrs_prints_its_table():
    text = _run("bench_flrs.py")
    assert "FLRS med us" in text and "floors" in text
    for m in ("3", "4", "5"):
        assert any(line.strip().startswith(m + " |") for line in text.splitlines())


@pytest.mark.timeout(300)
def test_bench_exact_prints_its_table():
    text = _run("bench_exact.py", "--count", "5", "--repeats", "1")
    assert "optimal" in text and "qoco raw" in text and "warm median" in text
    rows = [line.split() for line in text.splitlines() if line.strip()[:2].strip().isdigit()]
    assert {int(r[0]) for r in rows if r and r[0].isdigit()} >= set(range(3, 11))


@pytest.mark.timeout(300)
def test_soak_core_finds_nothing_claimed_valid_that_is_not():
    text = _run("soak_core.py", "--seconds", "5")
    # soak_core exits 1 when any of these is not zero; the lines must also be there.
    for line in ("invalid but claimed valid: 0", "auto not converged on feasible: 0",
                 "iteration cap exceeded: 0", "exceptions: 0"):
        assert line in text


@pytest.mark.timeout(300)
def test_analytic_exponent_prints_its_table():
    text = _run("analytic_exponent.py", "--count", "5")
    for name in ("fuzzy", "analytic n=1", "analytic n=3", "analytic n=5"):
        assert sum(line.startswith(name + " ") for line in text.splitlines()) == 6, name
    # the seed's examples converge for every weighting
    assert text.count("72/72    100.0%") == 4 * 4
