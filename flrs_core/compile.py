"""``python -m flrs_core.compile`` (also ``flrs-compile``): fill the kernel cache ahead of
time, so that the first solver start after an install loads instead of compiling.

``--jobs 2`` (the default on a machine with two or more cores) compiles the two halves of
:func:`flrs_core.warmup` in two processes at once, then loads every kernel here (and
compiles whatever the other process did not leave in the cache).  Prints where the cache
is, how long it took and how many kernels were compiled or loaded; exit code 0, or 1 if
a kernel failed to compile.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time


def main(argv=None) -> int:
    from . import _numba_cache
    from .api import warmup

    p = argparse.ArgumentParser(prog="flrs-compile", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--jobs",
        type=int,
        choices=(1, 2),
        default=2 if (os.cpu_count() or 1) >= 2 else 1,
        help="processes that compile at once (default: 2 on two or more cores)",
    )
    p.add_argument("--part", type=int, choices=(0, 1), help=argparse.SUPPRESS)
    args = p.parse_args(argv)

    def say(text):
        print(f"flrs-compile: {text}", flush=True)

    if args.part is not None:  # one half, in the second process
        try:
            warmup(part=args.part)
        except Exception as exc:  # noqa: BLE001 - reported, exit 1
            say(f"failed (half {args.part}): {exc!r}")
            return 1
        return 0
    t0 = time.perf_counter()
    try:
        if args.jobs == 2 and _numba_cache.cached_index_count() == 0:
            say(
                f"compiling the numba kernels into {_numba_cache.cache_dir()} in two "
                "processes (the first start of this version: two to three minutes on two "
                "cores, longer when they are busy)"
            )
            other = subprocess.Popen([sys.executable, "-m", "flrs_core.compile", "--part", "1"])
            try:
                warmup(part=0)
            finally:
                code = other.wait()
            if code != 0:
                return 1
            warmup()  # everything, loaded (or compiled: what the other process lost)
        else:
            warmup(progress=say)
    except Exception as exc:  # noqa: BLE001 - reported, exit 1
        say(f"failed: {exc!r}")
        return 1
    _, loaded, compiled = _numba_cache.kernel_counts()
    say(
        f"kernels ready in {time.perf_counter() - t0:.1f} s ({compiled} compiled, {loaded} "
        f"loaded from {_numba_cache.cache_dir()})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
