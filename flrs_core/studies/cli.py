"""``flrs-study``: run the studies and write their PNG plots and CSV data.

Usage::

    flrs-study all --out DIR [--quick]
    flrs-study planar|random|offset|friction|two-contact|transitions|general|peers --out DIR [--quick]

``--quick`` is a reduced version (fewer timing repeats, fewer random instances, a shorter
offset sweep) for tests; the figures and files are the same.  A short text summary is
printed; ``flrs-study all`` ends with the list of files written.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

__all__ = ["STUDIES", "run_study", "main"]


def _planar(out, quick):
    from .planar import run_planar
    return run_planar(out, quick)


def _random(out, quick):
    from .planar import run_random
    return run_random(out, quick)


def _offset(out, quick):
    from .sensitivity import run_offset
    return run_offset(out, quick)


def _friction(out, quick):
    from .sensitivity import run_friction
    return run_friction(out, quick)


def _two_contact(out, quick):
    from .convergence import run_two_contact
    return run_two_contact(out, quick)


def _transitions(out, quick):
    from .transitions import run_transitions
    return run_transitions(out, quick)


def _general(out, quick):
    from .general import run_general
    return run_general(out, quick)


def _peers(out, quick):
    from .peers import run_peers
    return run_peers(out, quick)


#: Subcommand -> (runner, one-line description with the seed's figures).
STUDIES = {
    "planar": (_planar, "72 planar wrenches on the 3/4/5-contact spheres (Figures 7.2-7.8)"),
    "random": (_random, "72 random spatial wrenches, 5 contacts (Figures 7.9, 7.10)"),
    "offset": (_offset, "convergence offset sensitivity, 3 contacts (Figures 7.11, 7.12)"),
    "friction": (_friction, "friction sensitivity mu = 0.4/0.5/0.6 (Figures 7.13, 7.14)"),
    "two-contact": (_two_contact, "two-contact convergence and per-contact cone pictures (Figures 6.2-6.4)"),
    "transitions": (_transitions, "contact transitions 2, 4, 5 (Figures A.1-A.6)"),
    "general": (_general, "random grasps m = 2..10: FLRS success, iterations, norm gap, auto"),
    "peers": (_peers, "time per solve vs Clarabel, SLSQP, QOCO, DAQP pyramids, m = 3..10"),
}


def run_study(name: str, out, quick: bool = False):
    """Run one study into directory ``out`` (created); returns its :class:`~.common.Report`."""
    if name not in STUDIES:
        raise ValueError(f"unknown study {name!r}; valid: {', '.join(STUDIES)}")
    from .. import warmup

    warmup()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return STUDIES[name][0](out, quick)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="flrs-study", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="study", required=True, metavar="STUDY")
    for name, (_, text) in [("all", (None, "every study below, in order"))] + list(STUDIES.items()):
        s = sub.add_parser(name, help=text, description=text)
        s.add_argument("--out", required=True, type=Path, help="output directory (created)")
        s.add_argument("--quick", action="store_true", help="reduced version (seconds, for tests)")
    return p


def main(argv=None) -> int:
    """Console entry point ``flrs-study``; returns the exit status (0 on success)."""
    args = _parser().parse_args(argv)
    names = list(STUDIES) if args.study == "all" else [args.study]
    t_all = time.perf_counter()
    files = []
    for name in names:
        t0 = time.perf_counter()
        rep = run_study(name, args.out, args.quick)
        files += rep.files
        print(f"== {name}: {STUDIES[name][1]} [{time.perf_counter() - t0:.1f} s]")
        for line in rep.lines:
            print("   " + line)
        sys.stdout.flush()
    if args.study == "all":
        print(f"== wrote {len(files)} files into {args.out} in {time.perf_counter() - t_all:.1f} s")
    return 0
