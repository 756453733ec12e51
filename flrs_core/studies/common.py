"""Shared pieces of the studies: the seed's wrench sets, timing, CSV files, plotting.

* :func:`planar_wrenches` -- eq. (7.2): ``Q = (cos t, sin t, 0, 0, 0, 0)``,
  ``t = i pi / 36``, i = 1..72.
* :func:`random_spatial_wrenches` -- section 7.4: every element uniform in [-1, 1].
* :func:`time_per_call` -- wall time of one call [s] (median of repeated single calls),
  measured in the same process and run as the numbers it is compared with.  The seed
  counted MATLAB floating point operations (FPOs); flop counting does not exist for
  compiled code, so the studies report wall time and iterations instead, and print the
  seed's FPO ratios beside the measured time ratios.
* :func:`write_csv` -- every plot's data goes into a CSV next to the PNG.
* :func:`pyplot` -- matplotlib, imported on first use with the Agg backend.
"""

from __future__ import annotations

import csv
import math
import os
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = [
    "PLANAR_COUNT",
    "planar_angles",
    "planar_wrenches",
    "random_spatial_wrenches",
    "time_per_call",
    "time_samples",
    "timed",
    "rms",
    "percentile",
    "write_csv",
    "pyplot",
    "save_figure",
    "Report",
    "cpu_model",
    "seed_iterations",
]

#: Number of planar wrenches of eq. (7.2).
PLANAR_COUNT = 72


def planar_angles(count: int = PLANAR_COUNT) -> np.ndarray:
    """Wrench angles ``t = i pi / 36`` [rad], i = 1..count (eq. 7.2)."""
    return np.arange(1, count + 1) * math.pi / 36.0


def planar_wrenches(count: int = PLANAR_COUNT) -> np.ndarray:
    """The seed's planar wrenches (count, 6), eq. (7.2): unit force in the x-y plane [N]."""
    t = planar_angles(count)
    Q = np.zeros((count, 6))
    Q[:, 0] = np.cos(t)
    Q[:, 1] = np.sin(t)
    return Q


def random_spatial_wrenches(seed: int, count: int = PLANAR_COUNT) -> np.ndarray:
    """Random wrenches (count, 6), each element uniform in [-1, 1] [N, N m] (section 7.4)."""
    return np.random.default_rng(seed).uniform(-1.0, 1.0, size=(count, 6))


def seed_iterations(iterations) -> np.ndarray:
    """FLRS iterations as the seed counts them: the pseudoinverse start is iteration 1."""
    return np.asarray(iterations) + 1


def time_samples(fn, repeats: int, warmup: bool = True) -> np.ndarray:
    """Wall times [s] of ``repeats`` single calls of ``fn()`` (after one untimed call)."""
    if warmup:
        fn()
    out = np.empty(repeats)
    clock = time.perf_counter_ns
    for r in range(repeats):
        t0 = clock()
        fn()
        out[r] = clock() - t0
    return out * 1e-9


def time_per_call(fn, repeats: int) -> float:
    """Median wall time [s] of one call of ``fn()`` (see :func:`time_samples`)."""
    return float(np.median(time_samples(fn, max(1, repeats))))


def timed(fn, repeats: int = 1):
    """``(result of the first call, median wall time [s] over repeats calls)``.

    For slow calls (milliseconds): the first, result-producing call is timed too.
    """
    clock = time.perf_counter_ns
    t0 = clock()
    result = fn()
    times = [clock() - t0]
    for _ in range(max(1, repeats) - 1):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return result, float(np.median(times)) * 1e-9


def rms(x) -> float:
    """Root mean square of the finite entries of ``x``."""
    a = np.asarray(x, dtype=float)
    a = a[np.isfinite(a)]
    return float(math.sqrt(np.mean(a * a))) if a.size else float("nan")


def percentile(x, q) -> float:
    """``np.percentile`` of the finite entries (nan when there are none)."""
    a = np.asarray(x, dtype=float)
    a = a[np.isfinite(a)]
    return float(np.percentile(a, q)) if a.size else float("nan")


def write_csv(path: Path, header, rows) -> Path:
    """Write ``rows`` (iterables) under ``header`` to ``path``.

    Floats are written with 10 significant digits."""
    path = Path(path)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for row in rows:
            w.writerow([f"{x:.10g}" if isinstance(x, (float, np.floating)) else x for x in row])
    return path


def pyplot():
    """``matplotlib.pyplot`` with the non-interactive Agg backend (imported lazily)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: Path) -> Path:
    """Save ``fig`` as PNG (120 dpi) and close it."""
    plt = pyplot()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


@dataclass
class Report:
    """What a study produced: its files and a few summary lines for the console."""

    name: str
    files: list = field(default_factory=list)
    lines: list = field(default_factory=list)
    data: dict = field(default_factory=dict)

    def add(self, path) -> Path:
        self.files.append(Path(path))
        return Path(path)

    def say(self, text: str) -> None:
        self.lines.append(text)


def cpu_model() -> str:
    """The CPU model from /proc/cpuinfo (or ``platform.processor()``)."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def ensure_dir(out) -> Path:
    p = Path(out)
    os.makedirs(p, exist_ok=True)
    return p
