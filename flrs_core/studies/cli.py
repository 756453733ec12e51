"""``flrs-study``: run the studies and write their PNG plots and CSV data.

Usage::

    flrs-study all --out DIR [--quick]
    flrs-study STUDY --out DIR [--quick]
    flrs-study tune --out DIR [--quick] [--resume] [--workers N] [--seed S] [--algorithm ga|de] ...

STUDY is one of planar, random, offset, friction, two-contact, transitions, general,
peers, offset-friction, bounds, tuned.  ``--quick`` is a reduced version (fewer timing repeats,
fewer random instances, a shorter offset sweep) for tests; the figures and files are the
same.  A short text summary is
printed; ``flrs-study all`` ends with the list of files written.  Without the
``studies`` extra (matplotlib, qoco, daqp) a study stops with a one-line error naming
the install command and exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path

__all__ = ["STUDIES", "run_study", "main"]

#: Modules of the ``studies`` extra of setup.py (imported lazily by the studies), and the
#: command that installs them.
EXTRA_MODULES = ("matplotlib", "qoco", "daqp")
EXTRA_HINT = "pip install 'flrs_ros[studies]'"


#: Subcommand -> (module of this package, its runner, one-line description with the seed's
#: figures).  Modules are imported only when their study runs (matplotlib is heavy).
STUDIES = {
    "planar": (
        "planar",
        "run_planar",
        "72 planar wrenches on the 3/4/5-contact spheres (Figures 7.2-7.8)",
    ),
    "random": (
        "planar",
        "run_random",
        "72 random spatial wrenches, 5 contacts (Figures 7.9, 7.10)",
    ),
    "offset": (
        "sensitivity",
        "run_offset",
        "convergence offset sensitivity, 3 contacts (Figures 7.11, 7.12)",
    ),
    "friction": (
        "sensitivity",
        "run_friction",
        "friction sensitivity mu = 0.4/0.5/0.6 (Figures 7.13, 7.14)",
    ),
    "two-contact": (
        "convergence",
        "run_two_contact",
        "two-contact convergence and per-contact cone pictures (Figures 6.2-6.4)",
    ),
    "transitions": (
        "transitions",
        "run_transitions",
        "contact transitions 2, 4, 5 (Figures A.1-A.6)",
    ),
    "general": (
        "general",
        "run_general",
        "random grasps m = 2..10: FLRS success, iterations, norm gap, auto",
    ),
    "peers": (
        "peers",
        "run_peers",
        "time per solve vs Clarabel, SLSQP, QOCO, DAQP pyramids, m = 3..10",
    ),
    "offset-friction": (
        "offset_friction",
        "run_offset_friction",
        "convergence offset dX against friction mu = 0.1..1.5, the 'auto' law (seed 8.2)",
    ),
    "bounds": (
        "bounds",
        "run_bounds",
        "FLRS with normal force bounds: ceilings and minimum grips, seed spheres and random grasps",
    ),
    "capacity": (
        "capacity",
        "run_capacity",
        "wrench capacity over the seed's planar directions, spheres with and without ceilings",
    ),
    "tuned": (
        "heldout",
        "run_heldout",
        "seed vs tuned rule base, with and without offset 'auto', held-out grasps m = 3..10",
    ),
}


def run_study(name: str, out, quick: bool = False):
    """Run one study into directory ``out`` (created); returns its :class:`~.common.Report`."""
    if name not in STUDIES:
        raise ValueError(f"unknown study {name!r}; valid: {', '.join(STUDIES)}")
    from .. import warmup

    warmup()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    module, runner, _ = STUDIES[name]
    return getattr(importlib.import_module(f".{module}", __package__), runner)(out, quick)


def _add_tune_parser(sub) -> None:
    """``tune``: the rule-base search (:mod:`.tune`); not part of ``all`` (it is a search)."""
    text = (
        "evolutionary search over the 7 x 7 rule base (seed section 8.2); "
        "writes tuned_rule_base.json"
    )
    s = sub.add_parser("tune", help=text, description=text)
    s.add_argument(
        "--out", required=True, type=Path, help="output directory (created); holds the checkpoint"
    )
    s.add_argument("--quick", action="store_true", help="tiny search (seconds, for CI)")
    s.add_argument("--resume", action="store_true", help="continue from OUT/tune_checkpoint.json")
    s.add_argument("--workers", type=int, default=None, help="processes (default: every core)")
    s.add_argument("--seed", type=int, default=1, help="seed of the search (default 1)")
    s.add_argument(
        "--algorithm",
        choices=("ga", "de"),
        default="ga",
        help="genetic algorithm (default) or differential evolution",
    )
    s.add_argument("--population", type=int, default=None, help="population size")
    s.add_argument("--generations", type=int, default=None, help="generations")
    s.add_argument(
        "--train-count", type=int, default=None, help="random instances per m (before feasibility)"
    )
    s.add_argument(
        "--sets", action="store_true", help="search the inner input centres and singletons too"
    )
    s.add_argument(
        "--gap-weight",
        type=float,
        default=None,
        help="weight of the mean norm gap in the fitness (default tune.GAP_WEIGHT)",
    )
    s.add_argument(
        "--time-limit", type=float, default=None, help="stop after this many seconds of search"
    )


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="flrs-study",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="study", required=True, metavar="STUDY")
    for name, text in [("all", "every study below, in order")] + [
        (n, text) for n, (_, _, text) in STUDIES.items()
    ]:
        s = sub.add_parser(name, help=text, description=text)
        s.add_argument("--out", required=True, type=Path, help="output directory (created)")
        s.add_argument("--quick", action="store_true", help="reduced version (seconds, for tests)")
    _add_tune_parser(sub)
    return p


def main(argv=None) -> int:
    """Console entry point ``flrs-study``; returns the exit status (0 on success)."""
    args = _parser().parse_args(argv)
    if args.study == "tune":
        from .. import warmup
        from .tune import main_tune

        warmup()
        return main_tune(args)
    names = list(STUDIES) if args.study == "all" else [args.study]
    t_all = time.perf_counter()
    files = []
    for name in names:
        t0 = time.perf_counter()
        try:
            rep = run_study(name, args.out, args.quick)
        except ModuleNotFoundError as exc:
            missing = (exc.name or "").split(".")[0]
            if missing not in EXTRA_MODULES:
                raise  # not the optional extra: a real bug, keep the traceback
            print(
                f"flrs-study: error: study {name!r} needs {missing}, which is not installed; "
                f"install the studies extra: {EXTRA_HINT}",
                file=sys.stderr,
            )
            return 2
        files += rep.files
        print(f"== {name}: {STUDIES[name][2]} [{time.perf_counter() - t0:.1f} s]")
        for line in rep.lines:
            print("   " + line)
        sys.stdout.flush()
    if args.study == "all":
        print(f"== wrote {len(files)} files into {args.out} in {time.perf_counter() - t_all:.1f} s")
    return 0
