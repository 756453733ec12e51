"""``python -m flrs_core.compile`` (also ``flrs-compile``): fill the kernel cache ahead of
time, so that the first solver start after an install loads instead of compiling.

Prints where the cache is, how long it took and how many kernels were compiled or
loaded; exit code 0, or 1 if a kernel failed to compile.
"""

from __future__ import annotations

import sys


def main(argv=None) -> int:
    from . import _numba_cache
    from .api import warmup

    def say(text):
        print(f"flrs-compile: {text}", flush=True)

    try:
        seconds = warmup(progress=say)
    except Exception as exc:  # noqa: BLE001 - reported, exit 1
        say(f"failed: {exc!r}")
        return 1
    _, loaded, compiled = _numba_cache.kernel_counts()
    say(
        f"kernels ready in {seconds:.1f} s ({compiled} compiled, {loaded} loaded from "
        f"{_numba_cache.cache_dir()})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
