"""Rule-base presets, convergence_offset="auto" and the search of flrs-study tune.

The tuned preset's stored score is regenerated here on its whole training set (built
from the provenance), so a preset file that does not match its provenance fails.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from flrs_core import SEED_GRASPS, FLRSInputError, solve, solve_batch
from flrs_core import flrs as F
from flrs_core import rule_bases as RB
from flrs_core.studies import cli
from flrs_core.studies import tune as T
from flrs_core.studies.common import planar_wrenches


def test_seed_preset_is_the_default():
    g = SEED_GRASPS[4]
    for Q in planar_wrenches()[::9]:
        a, b = solve(g, Q), solve(g, Q, rule_base="seed")
        assert a.iterations == b.iterations and np.array_equal(a.forces, b.forces)


def test_tuned_preset_is_a_valid_symmetric_base_with_provenance():
    p = RB.preset("tuned")
    assert p.rule_base.shape == (7, 7) and p.rule_base.min() >= 1 and p.rule_base.max() <= 7
    assert np.array_equal(p.rule_base, p.rule_base.T)
    assert np.all(np.diff(p.input_centers) > 0) and np.all(np.diff(p.output_singletons) > 0)
    assert not np.array_equal(p.rule_base, F.RULE_BASE)
    for key in ("command", "search", "training_set", "score", "seed_rule_base_score"):
        assert key in p.provenance, key
    assert p.provenance["command"].startswith("flrs-study tune")
    assert p.provenance["score"]["seed_failures"] == 0


def test_unknown_preset_and_offset_are_refused():
    g = SEED_GRASPS[3]
    with pytest.raises(FLRSInputError, match="rule_base"):
        solve(g, np.ones(6), rule_base="best")
    with pytest.raises(FLRSInputError, match="convergence_offset"):
        solve(g, np.ones(6), convergence_offset="fast")


def test_tuned_keeps_the_seed_examples_72_of_72():
    Q = planar_wrenches()
    for m in (3, 4, 5):
        for opts in ({"rule_base": "tuned"}, {"rule_base": "tuned", "convergence_offset": "auto"}):
            assert int(solve_batch(SEED_GRASPS[m], Q, **opts).converged.sum()) == 72, (m, opts)


def test_explicit_sets_override_the_preset_sets():
    p = RB.preset("tuned")
    g, Q = SEED_GRASPS[5], planar_wrenches()[7]
    a = solve(g, Q, rule_base="tuned")
    b = solve(
        g,
        Q,
        rule_base=p.rule_base,
        input_centers=p.input_centers,
        output_singletons=p.output_singletons,
    )
    assert np.array_equal(a.forces, b.forces)
    c = solve(
        g,
        Q,
        rule_base="tuned",
        input_centers=F.INPUT_CENTERS,
        output_singletons=F.OUTPUT_SINGLETONS,
    )
    d = solve(g, Q, rule_base=p.rule_base)
    assert np.array_equal(c.forces, d.forces)


def test_auto_offset_is_the_fitted_law_at_the_mean_friction():
    from flrs_core.random_grasps import random_instances

    for inst in random_instances(5, 6, 4):
        g, Q = inst.grasp, inst.wrench
        for rb in ("seed", "tuned"):
            for rel in (False, True):
                law = RB.offset_law(rb, rel)
                dx = law(float(np.mean(g.friction)))
                assert law.low <= dx <= law.high
                a = solve(g, Q, rule_base=rb, convergence_offset="auto", relative_offset=rel)
                b = solve(g, Q, rule_base=rb, convergence_offset=dx, relative_offset=rel)
                assert a.iterations == b.iterations and np.array_equal(a.forces, b.forces)
        batch = solve_batch(g, Q[None, :], convergence_offset="auto", rule_base="tuned")
        assert np.array_equal(
            batch.forces[0], solve(g, Q, convergence_offset="auto", rule_base="tuned").forces
        )


def test_auto_offset_law_is_the_packaged_fit():
    doc = json.loads(
        (RB.resources.files("flrs_core") / "data" / "convergence_offset_law.json").read_text()
    )
    for rb in ("seed", "tuned"):
        law = RB.offset_law(rb)
        assert (
            law.a == doc["laws"][rb]["absolute"]["a"] and law.b == doc["laws"][rb]["absolute"]["b"]
        )


@pytest.fixture(scope="module")
def training_set():
    ts = RB.preset("tuned").provenance["training_set"]
    return T.build_training_set(ts["seed"], ts["count_per_m"], tuple(ts["m"]))


def test_tuned_preset_regenerates_its_stored_score(training_set):
    prov = RB.preset("tuned").provenance
    assert len(training_set.grasps) == prov["training_set"]["feasible"]
    s = T.evaluate({"rule_base": "tuned"}, training_set, prov["fitness"]["GAP_WEIGHT"])
    want = prov["score"]
    assert s.converged == want["converged"] and s.seed_failures == 0
    for key in ("share", "mean_gap", "median_gap", "mean_iterations", "fitness"):
        assert getattr(s, key) == pytest.approx(want[key], rel=1e-9, abs=1e-12), key
    seed = T.evaluate({"rule_base": "seed"}, training_set, prov["fitness"]["GAP_WEIGHT"])
    assert seed.converged == prov["seed_rule_base_score"]["converged"]
    assert s.fitness < seed.fitness and s.converged > seed.converged


def test_a_wrong_preset_would_not_regenerate_the_score(training_set):
    """The regeneration test can fail: one changed rule moves the score."""
    p = RB.preset("tuned")
    want = p.provenance["score"]
    changed = 0
    for a, b in ((0, 0), (3, 3), (2, 4)):
        rb = p.rule_base.copy()
        rb[a, b] = rb[b, a] = 1 + (rb[a, b] % 7)
        s = T.evaluate(
            {
                "rule_base": rb,
                "input_centers": p.input_centers,
                "output_singletons": p.output_singletons,
            },
            training_set,
        )
        changed += s.converged != want["converged"] or s.mean_iterations != pytest.approx(
            want["mean_iterations"]
        )
    assert changed >= 2


def test_genome_round_trip():
    g = T.Genome(sets=True)
    x = g.seed_vector()
    opts = g.options(x)
    assert np.array_equal(np.array(opts["rule_base"]), F.RULE_BASE)
    assert np.allclose(opts["input_centers"], F.INPUT_CENTERS)
    assert np.allclose(opts["output_singletons"], F.OUTPUT_SINGLETONS)
    y = g.repair(np.concatenate([np.full(28, 9.4), [0.9, 0.1, 0.5, 0.5]]))
    assert np.all(y[:28] == 7) and y[28] < y[29] and y[30] < y[31]


def _cfg(**kw):
    return T.SearchConfig(population=6, generations=2, sets=True, train_count=3, **kw)


def test_search_resumes_bit_identically(tmp_path):
    lines = []
    whole = T.run_search(_cfg(), tmp_path / "a", workers=1, progress=lines.append, plot=False)
    assert sum(line.startswith("gen ") for line in lines) == 3  # generations 0, 1, 2
    T.run_search(
        T.SearchConfig(**{**_cfg().key(), "generations": 1}),
        tmp_path / "b",
        workers=1,
        progress=lambda s: None,
        plot=False,
    )
    ck = json.loads((tmp_path / "b" / "tune_checkpoint.json").read_text())
    ck["config"]["generations"] = 2
    (tmp_path / "b" / "tune_checkpoint.json").write_text(json.dumps(ck))
    resumed = T.run_search(
        _cfg(), tmp_path / "b", workers=1, resume=True, progress=lambda s: None, plot=False
    )
    assert (
        resumed["population"] == whole["population"]
        and resumed["best_score"] == whole["best_score"]
    )
    with pytest.raises(ValueError, match="another configuration"):
        T.run_search(
            _cfg(seed=2),
            tmp_path / "b",
            workers=1,
            resume=True,
            progress=lambda s: None,
            plot=False,
        )


def test_cli_quick_in_parallel_matches_one_worker(tmp_path, capsys):
    args = [
        "tune",
        "--quick",
        "--population",
        "6",
        "--generations",
        "2",
        "--train-count",
        "3",
        "--sets",
    ]
    assert cli.main(args + ["--out", str(tmp_path / "p"), "--workers", "2"]) == 0
    out = capsys.readouterr().out
    assert out.count("\ngen ") + out.startswith("gen ") >= 3 and "== tune: best" in out
    assert cli.main(args + ["--out", str(tmp_path / "s"), "--workers", "1"]) == 0
    a = json.loads((tmp_path / "p" / "tuned_rule_base.json").read_text())
    b = json.loads((tmp_path / "s" / "tuned_rule_base.json").read_text())
    assert a["rule_base"] == b["rule_base"] and a["provenance"]["score"] == b["provenance"]["score"]
    for name in ("tune_history.csv", "tune_fitness.png", "tune_checkpoint.json"):
        assert (tmp_path / "p" / name).stat().st_size > 100, name
