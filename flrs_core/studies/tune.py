"""``flrs-study tune``: an evolutionary search over the FLRS rule base (seed, section 8.2).

The seed closes with "This research has not included significant exploration of the
rulebase space ... Typical methods for such exploration use automatic genetic
algorithms".  With the exact optimum at hand in microseconds (``method="optimal"``),
each candidate is scored on a training set of random feasible grasps and the seed's own
examples:

* training set (:func:`build_training_set`): the instances of
  :func:`flrs_core.random_grasps.random_instances` (the general study's shapes, families
  and frictions U(0.2, 1.0); m = 3..10) that the exact solver certifies feasible, with
  their minimum norms;
* constraint: the seed's 72 planar wrenches on its 3-, 4- and 5-contact spheres must
  all converge (216 solves; each failure costs 1 in the fitness, more than everything
  else together);
* fitness (lower is better; :func:`fitness`):
  ``J = seed_failures + (1 - share) + GAP_WEIGHT mean_gap + ITERATION_WEIGHT mean_its
  + penalties`` with ``share`` the converged share within 30 updates, ``mean_gap`` the mean relative
  norm gap to the optimum and ``mean_its`` the mean updates, both over the converged
  instances.  The weights make it lexicographic in practice: one instance of ~1,200
  (0.08 %) outweighs a 0.8 % change of the mean gap or 1.7 mean updates.  Two stiff
  penalties keep the median gap, and the mean updates on the instances both converge
  on, no higher than the seed base's: the tuned base must buy convergence, not pay for
  it in force (an unconstrained search reaches 84 % at a 41 % median gap; docs/studies.md).

Genome (:class:`Genome`): the 28 upper-triangle entries of a symmetric 7 x 7 base (ints
1..7, :func:`flrs_core.rule_bases.symmetric_rule_base`), optionally (``--sets``) two
inner input centres and two inner output singletons (the sets stay odd-symmetric, the
ends at +-1: the step (5.54) is scale invariant, so only the singletons' ratios matter).

Algorithms: ``ga`` (the seed's proposal: tournament selection, uniform crossover,
ordinal +-1 and reset mutation, elitism; the population starts from the seed's base and
its mutants) and ``de`` (differential evolution rand/1/bin on the rounded relaxation).
Evaluations run in a ``multiprocessing`` pool (fork; results do not depend on the worker
count); every generation prints one progress line and rewrites a JSON checkpoint from
which ``--resume`` continues bit-identically.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .. import SEED_GRASPS, exact, solve, solve_batch
from .. import flrs as _flrs
from ..random_grasps import random_instances
from ..rule_bases import rule_base_genes, symmetric_rule_base
from .common import cpu_model, planar_wrenches, write_csv

__all__ = [
    "TRAIN_SEED",
    "CONTACT_COUNTS",
    "TRAIN_COUNT",
    "QUICK_COUNT",
    "GAP_WEIGHT",
    "ITERATION_WEIGHT",
    "TrainingSet",
    "build_training_set",
    "Score",
    "fitness",
    "evaluate",
    "Genome",
    "SearchConfig",
    "run_search",
    "main_tune",
]

#: Seed of the training set's random grasps (the held-out set uses GENERAL_SEED, 2024).
TRAIN_SEED = 17
CONTACT_COUNTS = tuple(range(3, 11))
#: Random instances per m (before the infeasible ones are dropped): full and --quick.
TRAIN_COUNT = 300
QUICK_COUNT = 20
GAP_WEIGHT = 0.1
ITERATION_WEIGHT = 0.0005
GAP_PENALTY = 5.0
ITERATION_PENALTY = 0.05
#: The seed's iteration cap (n_max), under which convergence is counted.
CAP = _flrs.MAX_ITERATIONS


# --------------------------------------------------------------------------------------
# training set and score
# --------------------------------------------------------------------------------------
@dataclass
class TrainingSet:
    """Feasible random instances with their optimal norms, and the seed's sphere cases."""

    seed: int
    count: int
    counts: tuple
    grasps: list = field(default_factory=list)
    wrenches: list = field(default_factory=list)
    m: list = field(default_factory=list)
    optimal_norm: list = field(default_factory=list)
    drawn: int = 0
    #: The seed rule base's updates per instance (-1 where it does not converge) and its
    #: median norm gap: the references of the constraints (see :func:`evaluate`).
    seed_updates: np.ndarray = None
    seed_median_gap: float = math.nan

    def describe(self) -> dict:
        return {
            "generator": "flrs_core.random_grasps.random_instances",
            "seed": self.seed,
            "count_per_m": self.count,
            "m": list(self.counts),
            "drawn": self.drawn,
            "feasible": len(self.grasps),
            "constraint": "72 planar wrenches (eq. 7.2) on SEED_GRASPS[3], [4], [5] all converge",
        }


def build_training_set(
    seed: int = TRAIN_SEED, count: int = TRAIN_COUNT, counts=CONTACT_COUNTS
) -> TrainingSet:
    """The feasible instances of ``random_instances(seed, m, count)`` for m in ``counts``.

    Feasibility and the minimum norm come from ``exact.solve_optimal`` (certified
    forces); instances it calls infeasible (or cannot decide) are dropped.
    """
    ts = TrainingSet(seed, count, tuple(counts))
    for m in counts:
        for inst in random_instances(seed, m, count):
            ts.drawn += 1
            o = exact.solve_optimal(inst.grasp, inst.wrench)
            if o.status.value != "converged":
                continue
            ts.grasps.append(inst.grasp)
            ts.wrenches.append(np.ascontiguousarray(inst.wrench, dtype=np.float64))
            ts.m.append(m)
            ts.optimal_norm.append(o.force_norm)
    ups, gaps = [], []
    for g, Q, no in zip(ts.grasps, ts.wrenches, ts.optimal_norm):
        r = solve(g, Q)
        ups.append(r.iterations if r.converged else -1)
        if r.converged:
            gaps.append((r.force_norm - no) / max(no, 1e-12))
    ts.seed_updates = np.array(ups, dtype=np.int64)
    ts.seed_median_gap = float(np.median(gaps)) if gaps else math.nan
    return ts


class Score(NamedTuple):
    """One candidate on a training set (see the module docstring)."""

    instances: int
    converged: int
    share: float
    mean_gap: float
    median_gap: float
    mean_iterations: float
    seed_failures: int
    fitness: float
    #: mean updates on the instances both this candidate and the seed's base converge on,
    #: and the seed's on the same instances
    both_iterations: float = math.nan
    seed_both_iterations: float = math.nan

    def line(self) -> str:
        return (
            f"J={self.fitness:.5f} share {self.share:6.2%} ({self.converged}/{self.instances}) "
            f"gap mean/med {self.mean_gap:6.2%}/{self.median_gap:6.2%} it "
            f"{self.mean_iterations:5.2f} "
            f"seed-fail {self.seed_failures} | both-conv it {self.both_iterations:5.2f} "
            f"(seed {self.seed_both_iterations:5.2f})"
        )


def fitness(
    share: float,
    mean_gap: float,
    mean_iterations: float,
    seed_failures: int,
    gap_weight: float = GAP_WEIGHT,
    gap_excess: float = 0.0,
    iteration_excess: float = 0.0,
) -> float:
    """``J = seed_failures + (1 - share) + gap_weight mean_gap + ITERATION_WEIGHT mean_its
    + GAP_PENALTY gap_excess + ITERATION_PENALTY iteration_excess``.

    ``gap_excess`` = how far the median gap exceeds the seed base's (>= 0),
    ``iteration_excess`` = how far the mean updates on the instances both converge on
    exceed the seed base's (>= 0): the constraints "no more force, no more updates than
    the seed" as stiff penalties (1 % of median gap over costs 5 % of share).
    """
    if not math.isfinite(mean_gap):
        mean_gap, mean_iterations = 10.0, float(CAP)
    return (
        seed_failures
        + (1.0 - share)
        + gap_weight * mean_gap
        + ITERATION_WEIGHT * mean_iterations
        + GAP_PENALTY * max(0.0, gap_excess)
        + ITERATION_PENALTY * max(0.0, iteration_excess)
    )


def seed_failures(options: dict) -> int:
    """Planar wrenches (of 3 x 72) that FLRS with ``options`` fails on the seed's spheres."""
    Q = planar_wrenches()
    return int(
        sum(72 - int(solve_batch(SEED_GRASPS[m], Q, **options).converged.sum()) for m in (3, 4, 5))
    )


def evaluate(
    options: dict, ts: TrainingSet, gap_weight: float = GAP_WEIGHT, constrained: bool = True
) -> Score:
    """Score FLRS with ``options`` (keyword options of ``solve``) on ``ts``.

    ``constrained``: add the penalties of :func:`fitness` for a median gap above the
    seed base's and for more updates than the seed base's where both converge.
    """
    gaps, its, both, seed_both = [], [], [], []
    for g, Q, no, su in zip(ts.grasps, ts.wrenches, ts.optimal_norm, ts.seed_updates):
        r = solve(g, Q, **options)
        if r.converged:
            gaps.append((r.force_norm - no) / max(no, 1e-12))
            its.append(r.iterations)
            if su >= 0:
                both.append(r.iterations)
                seed_both.append(su)
    n = len(ts.grasps)
    share = len(gaps) / n if n else 0.0
    mean_gap = float(np.mean(gaps)) if gaps else math.inf
    med_gap = float(np.median(gaps)) if gaps else math.inf
    mean_it = float(np.mean(its)) if its else math.inf
    b_it = float(np.mean(both)) if both else math.nan
    s_it = float(np.mean(seed_both)) if both else math.nan
    fails = seed_failures(options)
    gap_excess = med_gap - ts.seed_median_gap if constrained else 0.0
    it_excess = (b_it - s_it) if (constrained and both) else 0.0
    return Score(
        n,
        len(gaps),
        share,
        mean_gap,
        med_gap,
        mean_it,
        fails,
        fitness(share, mean_gap, mean_it, fails, gap_weight, gap_excess, it_excess),
        b_it,
        s_it,
    )


# --------------------------------------------------------------------------------------
# genome
# --------------------------------------------------------------------------------------
#: Bounds of the optional set genes: inner centres (c1, c2), inner singletons (s1, s2).
SET_LOW, SET_HIGH, SET_GAP = 0.02, 0.98, 0.02
SEED_SETS = (
    float(_flrs.INPUT_CENTERS[4]),
    float(_flrs.INPUT_CENTERS[5]),
    float(_flrs.OUTPUT_SINGLETONS[4]),
    float(_flrs.OUTPUT_SINGLETONS[5]),
)


class Genome:
    """Decoding of a genome vector: 28 rule genes (rounded, clipped to 1..7), then, with
    ``sets``, ``(c1, c2, s1, s2)`` giving centres ``(-1, -c2, -c1, 0, c1, c2, 1)`` and
    singletons ``(-1, -s2, -s1, 0, s1, s2, 1)``."""

    def __init__(self, sets: bool):
        self.sets = bool(sets)
        self.size = 28 + (4 if sets else 0)

    def seed_vector(self) -> np.ndarray:
        x = rule_base_genes(_flrs.RULE_BASE).astype(float)
        return np.concatenate([x, SEED_SETS]) if self.sets else x

    @staticmethod
    def _pair(a, b):
        lo, hi = sorted((float(a), float(b)))
        lo = min(max(lo, SET_LOW), SET_HIGH - SET_GAP)
        hi = min(max(hi, lo + SET_GAP), SET_HIGH)
        return lo, hi

    def repair(self, x: np.ndarray) -> np.ndarray:
        """The canonical vector (integers for rules, ordered in-bounds sets)."""
        y = np.array(x, dtype=float)
        y[:28] = np.clip(np.rint(y[:28]), 1, 7)
        if self.sets:
            y[28:30] = self._pair(y[28], y[29])
            y[30:32] = self._pair(y[30], y[31])
            y[28:] = np.round(y[28:], 4)  # keeps the preset file readable and the cache keyed
        return y

    def options(self, x) -> dict:
        """``solve`` options for genome ``x`` (hashable values: the option cache works)."""
        y = self.repair(x)
        rb = symmetric_rule_base(y[:28].astype(np.int64))
        opts = {"rule_base": tuple(map(tuple, rb.tolist()))}
        if self.sets:
            c1, c2, s1, s2 = y[28:].tolist()
            opts["input_centers"] = (-1.0, -c2, -c1, 0.0, c1, c2, 1.0)
            opts["output_singletons"] = (-1.0, -s2, -s1, 0.0, s1, s2, 1.0)
        return opts


# --------------------------------------------------------------------------------------
# worker pool
# --------------------------------------------------------------------------------------
_WORKER: dict = {}


def _init_worker(spec, sets, gap_weight=GAP_WEIGHT):
    if _WORKER.get("spec") != spec:  # fork inherits the parent's set; spawn rebuilds it
        _WORKER["ts"] = build_training_set(*spec)
        _WORKER["spec"] = spec
    _WORKER["genome"] = Genome(sets)
    _WORKER["gap_weight"] = gap_weight


def _eval_vector(x) -> tuple:
    from .. import warmup

    if not _WORKER.get("warm"):
        warmup()
        _WORKER["warm"] = True
    return tuple(evaluate(_WORKER["genome"].options(x), _WORKER["ts"], _WORKER["gap_weight"]))


# --------------------------------------------------------------------------------------
# search
# --------------------------------------------------------------------------------------
@dataclass
class SearchConfig:
    algorithm: str = "ga"
    seed: int = 1
    population: int = 64
    generations: int = 60
    sets: bool = False
    train_seed: int = TRAIN_SEED
    train_count: int = TRAIN_COUNT
    gap_weight: float = GAP_WEIGHT
    elite: int = 2
    tournament: int = 2
    crossover: float = 0.9
    mutation: float = 3.0 / 28.0
    reset: float = 0.2
    set_sigma: float = 0.05
    de_f: float = 0.6
    de_cr: float = 0.3

    def key(self) -> dict:
        return dict(self.__dict__)


def _tournament(rng, fit, k):
    idx = rng.integers(0, len(fit), size=k)
    return int(idx[np.argmin(fit[idx])])


def _ga_children(rng, pop, fit, cfg: SearchConfig, genome: Genome) -> np.ndarray:
    order = np.argsort(fit, kind="stable")
    kids = [pop[i].copy() for i in order[: cfg.elite]]
    while len(kids) < cfg.population:
        a = pop[_tournament(rng, fit, cfg.tournament)]
        b = pop[_tournament(rng, fit, cfg.tournament)]
        child = a.copy()
        if rng.uniform() < cfg.crossover:
            take = rng.uniform(size=genome.size) < 0.5
            child[take] = b[take]
        hit = rng.uniform(size=28) < cfg.mutation
        for j in np.flatnonzero(hit):
            if rng.uniform() < cfg.reset:
                child[j] = rng.integers(1, 8)
            else:
                child[j] += rng.choice((-1.0, 1.0))
        if genome.sets:
            hit = rng.uniform(size=4) < 0.25
            child[28:] += hit * rng.normal(0.0, cfg.set_sigma, size=4)
        kids.append(genome.repair(child))
    return np.array(kids)


def _de_trials(rng, pop, cfg: SearchConfig, genome: Genome) -> np.ndarray:
    n, d = pop.shape
    trials = np.empty_like(pop)
    for i in range(n):
        others = [j for j in range(n) if j != i]
        a, b, c = rng.choice(others, size=3, replace=False)
        v = pop[a] + cfg.de_f * (pop[b] - pop[c])
        cross = rng.uniform(size=d) < cfg.de_cr
        cross[rng.integers(0, d)] = True
        u = np.where(cross, v, pop[i])
        u[:28] = np.clip(u[:28], 0.5, 7.5)
        trials[i] = u
    return trials


def _initial_population(rng, cfg: SearchConfig, genome: Genome) -> np.ndarray:
    base = genome.seed_vector()
    pop = [base.copy()]
    while len(pop) < cfg.population:
        x = base.copy()
        if len(pop) % 2:  # half mutants of the seed's base, half random bases
            hit = rng.uniform(size=28) < 0.25
            x[:28] += hit * rng.choice((-1.0, 1.0), size=28)
        else:
            x[:28] = rng.integers(1, 8, size=28)
        if genome.sets:
            x[28:] += rng.normal(0.0, 0.1, size=4)
        pop.append(genome.repair(x))
    return np.array(pop)


class _Evaluator:
    """Scores vectors in the pool, each distinct canonical vector once per run."""

    def __init__(self, pool, genome: Genome):
        self.pool, self.genome, self.cache, self.count = pool, genome, {}, 0

    def __call__(self, vectors) -> list:
        keys = [tuple(self.genome.repair(x).tolist()) for x in vectors]
        todo = sorted({k for k in keys if k not in self.cache})
        if todo:
            results = (
                self.pool.map(_eval_vector, [np.array(k) for k in todo], chunksize=1)
                if self.pool is not None
                else [_eval_vector(np.array(k)) for k in todo]
            )
            for k, s in zip(todo, results):
                self.cache[k] = Score(*s)
            self.count += len(todo)
        return [self.cache[k] for k in keys]


def _save(path: Path, state: dict) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(state, indent=1))
    os.replace(tmp, path)


def run_search(
    cfg: SearchConfig,
    out: Path,
    *,
    workers: int | None = None,
    resume: bool = False,
    time_limit: float | None = None,
    progress=print,
    plot: bool = True,
) -> dict:
    """Run (or continue) the search; returns the final state (see the checkpoint file).

    Writes into ``out``: ``tune_checkpoint.json`` after every generation,
    ``tune_history.csv``, ``tune_fitness.png`` and ``tuned_rule_base.json`` (the preset
    document of the best genome, in the format of ``flrs_core/data``).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ckpt = out / "tune_checkpoint.json"
    genome = Genome(cfg.sets)
    workers = max(1, workers if workers is not None else (os.cpu_count() or 1))
    if resume and ckpt.exists():
        state = json.loads(ckpt.read_text())
        if state["config"] != cfg.key():
            raise ValueError(
                f"checkpoint {ckpt} was made with another configuration: "
                f"{state['config']} (asked for {cfg.key()})"
            )
        rng = np.random.default_rng()
        rng.bit_generator.state = state["rng"]
        progress(f"tune: resuming {ckpt} at generation {state['generation']}")
    else:
        state = None
        rng = np.random.default_rng(cfg.seed)
    t_build = time.perf_counter()
    spec = (cfg.train_seed, cfg.train_count)
    _init_worker(spec, cfg.sets, cfg.gap_weight)  # built once here; forked workers inherit it
    ts = _WORKER["ts"]
    t_build = time.perf_counter() - t_build
    progress(
        f"tune: training set seed {cfg.train_seed}, {cfg.train_count} per m for m = 3..10: "
        f"{len(ts.grasps)} feasible of {ts.drawn} ({t_build:.1f} s); {cfg.algorithm}, "
        f"population {cfg.population}, {cfg.generations} generations, "
        f"genes {'rules + sets' if cfg.sets else 'rules'}, {workers} worker(s)"
    )
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    pool = (
        ctx.Pool(workers, initializer=_init_worker, initargs=(spec, cfg.sets, cfg.gap_weight))
        if workers > 1
        else None
    )
    t0 = time.perf_counter()
    try:
        ev = _Evaluator(pool, genome)
        if state is None:
            pop = _initial_population(rng, cfg, genome)
            scores = ev(pop)
            state = {
                "version": 1,
                "config": cfg.key(),
                "generation": 0,
                "evaluations": ev.count,
                "elapsed": time.perf_counter() - t0,
                "history": [],
            }
            ev.count = 0
            state["seed_score"] = list(scores[0])
        else:
            pop = np.array(state["population"])
            scores = [Score(*s) for s in state["scores"]]
            for x, s in zip(pop, scores):
                ev.cache[tuple(genome.repair(x).tolist())] = s
            t0 -= state["elapsed"]
        fit = np.array([s.fitness for s in scores])

        def record():
            best = int(np.argmin(fit))
            b = scores[best]
            row = [
                state["generation"],
                b.fitness,
                b.share,
                b.mean_gap,
                b.median_gap,
                b.mean_iterations,
                b.seed_failures,
                float(np.mean(fit)),
                float(np.median(fit)),
                state["evaluations"],
                state["elapsed"],
            ]
            if not state["history"] or state["history"][-1][0] != row[0]:
                state["history"].append(row)
            state.update(
                population=pop.tolist(),
                scores=[list(s) for s in scores],
                rng=rng.bit_generator.state,
                best=pop[best].tolist(),
                best_score=list(b),
            )
            _save(ckpt, state)
            progress(
                f"gen {state['generation']:3d}/{cfg.generations} best {b.line()} | "
                f"median J {np.median(fit):.4f} | evals {state['evaluations']} | "
                f"{state['elapsed']:.0f} s"
            )

        if not state["history"]:
            record()
        while state["generation"] < cfg.generations:
            if time_limit is not None and state["elapsed"] >= time_limit:
                progress(
                    f"tune: time limit {time_limit:.0f} s reached at generation "
                    f"{state['generation']}"
                )
                break
            if cfg.algorithm == "ga":
                pop = _ga_children(rng, pop, fit, cfg, genome)
                scores = ev(pop)
                fit = np.array([s.fitness for s in scores])
            elif cfg.algorithm == "de":
                trials = _de_trials(rng, pop, cfg, genome)
                tscores = ev(trials)
                tfit = np.array([s.fitness for s in tscores])
                better = tfit <= fit
                pop = np.where(better[:, None], trials, pop)
                scores = [t if bt else s for t, s, bt in zip(tscores, scores, better)]
                fit = np.where(better, tfit, fit)
            else:
                raise ValueError(f"unknown algorithm {cfg.algorithm!r}; valid: ga, de")
            state["generation"] += 1
            state["evaluations"] = state.get("evaluations", 0) + ev.count
            ev.count = 0
            state["elapsed"] = time.perf_counter() - t0
            record()
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    _write_outputs(out, state, cfg, genome, ts, workers, plot)
    return state


def _write_outputs(
    out: Path,
    state: dict,
    cfg: SearchConfig,
    genome: Genome,
    ts: TrainingSet,
    workers,
    plot: bool = True,
):
    header = [
        "generation",
        "best_fitness",
        "best_share",
        "best_mean_gap",
        "best_median_gap",
        "best_mean_iterations",
        "best_seed_failures",
        "mean_fitness",
        "median_fitness",
        "evaluations",
        "elapsed_s",
    ]
    write_csv(out / "tune_history.csv", header, state["history"])
    best = np.array(state["best"])
    opts = genome.options(best)
    b = Score(*state["best_score"])
    s0 = Score(*state["seed_score"])
    argv = getattr(sys, "argv", [])
    doc = {
        "name": "tuned",
        "rule_base": [list(r) for r in opts["rule_base"]],
        "input_centers": list(opts.get("input_centers", _flrs.INPUT_CENTERS.tolist())),
        "output_singletons": list(opts.get("output_singletons", _flrs.OUTPUT_SINGLETONS.tolist())),
        "provenance": {
            "command": "flrs-study tune " + " ".join(argv[2:])
            if len(argv) > 2
            else "flrs-study tune",
            "search": {
                **cfg.key(),
                "generations_run": state["generation"],
                "evaluations": state["evaluations"],
                "elapsed_s": round(state["elapsed"], 1),
                "workers": workers,
            },
            "training_set": ts.describe(),
            "fitness": {
                "formula": "seed_failures + (1 - share) + GAP_WEIGHT mean_gap + "
                "ITERATION_WEIGHT mean_iterations + GAP_PENALTY max(0, median_gap - "
                "seed_median_gap) + ITERATION_PENALTY max(0, both_iterations - "
                "seed_both_iterations)",
                "GAP_WEIGHT": cfg.gap_weight,
                "ITERATION_WEIGHT": ITERATION_WEIGHT,
                "GAP_PENALTY": GAP_PENALTY,
                "ITERATION_PENALTY": ITERATION_PENALTY,
                "cap": CAP,
                "seed_median_gap": ts.seed_median_gap,
            },
            "score": b._asdict(),
            "seed_rule_base_score": s0._asdict(),
            "machine": (
                f"{cpu_model()} ({os.cpu_count()} logical), Python {platform.python_version()}"
            ),
            "date": time.strftime("%Y-%m-%d"),
        },
    }
    (out / "tuned_rule_base.json").write_text(json.dumps(doc, indent=1) + "\n")
    if plot:
        _plot_history(out, state)


def _plot_history(out: Path, state: dict):
    from .common import pyplot, save_figure

    H = np.array(state["history"], dtype=float)
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.0))
    a1.plot(H[:, 0], H[:, 1], "b.-", label="best J")
    a1.plot(H[:, 0], H[:, 8], "g--", label="median J of the population")
    s0 = Score(*state["seed_score"])
    a1.axhline(s0.fitness, color="r", ls=":", label="seed rule base")
    a1.set_xlabel("generation")
    a1.set_ylabel("fitness J (lower is better)")
    a1.set_yscale("log")
    a1.grid(alpha=0.3, which="both")
    a1.legend(fontsize=8)
    a2.plot(H[:, 0], 100 * H[:, 2], "b.-", label="best: converged share [%]")
    a2.plot(H[:, 0], 100 * H[:, 3], "m.-", label="best: mean norm gap [%]")
    a2.plot(H[:, 0], H[:, 5], "k.-", label="best: mean updates")
    a2.axhline(100 * s0.share, color="b", ls=":", lw=1)
    a2.axhline(100 * s0.mean_gap, color="m", ls=":", lw=1)
    a2.axhline(s0.mean_iterations, color="k", ls=":", lw=1)
    a2.set_xlabel("generation")
    a2.set_title("training set (dotted: seed rule base)", fontsize=9)
    a2.grid(alpha=0.3)
    a2.legend(fontsize=8)
    save_figure(fig, out / "tune_fitness.png")


def main_tune(args) -> int:
    """``flrs-study tune`` (argparse namespace of :mod:`.cli`)."""
    quick = args.quick
    cfg = SearchConfig(
        algorithm=args.algorithm,
        seed=args.seed,
        population=args.population or (8 if quick else SearchConfig.population),
        generations=args.generations
        if args.generations is not None
        else (3 if quick else SearchConfig.generations),
        sets=args.sets,
        gap_weight=GAP_WEIGHT if args.gap_weight is None else args.gap_weight,
        train_count=args.train_count or (QUICK_COUNT if quick else TRAIN_COUNT),
    )
    t0 = time.perf_counter()
    state = run_search(
        cfg,
        args.out,
        workers=args.workers,
        resume=args.resume,
        time_limit=args.time_limit,
        progress=lambda s: print(s, flush=True),
    )
    b, s0 = Score(*state["best_score"]), Score(*state["seed_score"])
    print(f"== tune: seed rule base {s0.line()}")
    print(f"== tune: best           {b.line()}")
    print(
        f"== tune: {state['generation']} generations, {state['evaluations']} evaluations, "
        f"{state['elapsed']:.1f} s searching, {time.perf_counter() - t0:.1f} s in all; "
        f"wrote {args.out}/tuned_rule_base.json"
    )
    return 0
