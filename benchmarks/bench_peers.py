"""FLRS against peer solvers: time per solve for m = 3..10 contacts (one pinned core).

Solvers (see ``flrs_core.studies.peers``): FLRS (``flrs_core.solve``), the exact optimum
(``exact.solve_optimal``), Clarabel called directly (``exact.solve_clarabel``), SLSQP on
Nakamura's problem, QOCO on the same SOCP, and the inscribed 4- and 8-sided friction
pyramid QP solved by DAQP (with its optimality gap against the exact cone optimum).
Feasible random "spread" grasps of ``flrs_core.random_grasps`` (spheres, ellipsoids,
boxes; friction 0.2-1.0; random wrenches).

Prints the machine (CPU model), the pinned core, median time per solve and the ratio to
FLRS per m, and per solver how many answers pass ``flrs_core.certify`` and their norm gap;
writes ``peers.csv`` and ``peers.png`` into ``--out``.

Run: ``python benchmarks/bench_peers.py [--quick] [--out DIR]`` (about a minute; the
same as ``flrs-study peers --out DIR``).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import flrs_core
from flrs_core.studies.peers import run_peers


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--out", type=Path, default=Path("bench_peers_out"), help="directory for peers.csv/png"
    )
    p.add_argument("--quick", action="store_true", help="m = 3, 5, 7 with 3 instances (seconds)")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    flrs_core.warmup()
    rep = run_peers(args.out, quick=args.quick)
    for line in rep.lines:
        print(line)
    print("files: " + ", ".join(str(f) for f in rep.files))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
