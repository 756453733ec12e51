"""The studies (flrs_core.studies): every file of ``flrs-study all --quick`` exists and holds
data, plus targeted numeric checks against the seed (eqs. 2.52, 2.63-2.66, section 7.2)."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from flrs_core import SEED_GRASPS, exact, solve
from flrs_core.studies import STUDIES, cli
from flrs_core.studies import baselines as B
from flrs_core.studies.common import planar_wrenches

#: file -> minimum number of CSV data rows (PNG: None).
EXPECTED = {
    "planar_m3.csv": 72,
    "planar_m4.csv": 72,
    "planar_m5.csv": 72,
    "planar_rms.csv": 3,
    "planar_norm_m3.png": None,
    "planar_norm_m4.png": None,
    "planar_norm_m5.png": None,
    "planar_cost_m3.png": None,
    "planar_cost_m4.png": None,
    "planar_cost_m5.png": None,
    "planar_rms_cost.png": None,
    "random.csv": 72,
    "random_norm.png": None,
    "random_cost.png": None,
    "offset.csv": 5,
    "offset.png": None,
    "friction.csv": 3 * 72,
    "friction_norm.png": None,
    "friction_cost.png": None,
    "two_contact.csv": 30 + 24 + 5,
    "two_contact_fig6_2.png": None,
    "two_contact_fig6_3.png": None,
    "two_contact_fig6_4.png": None,
    "convergence_cones_two_contact.png": None,
    "convergence_cones_m3.png": None,
    "convergence_paths_two_contact.csv": 2 * 5,
    "convergence_paths_m3.csv": 3 * 2,
    "transitions.csv": 31,
    "transitions_forces.png": None,
    "transitions_norm.png": None,
    "general.csv": 9,
    "general_instances.csv": 9 * 20,
    "general.png": None,
    "peers.csv": 3 * 7,
    "peers.png": None,
    "offset_friction.csv": 2 * 2 * 3 * 4,
    "offset_friction.png": None,
    "offset_friction_law.png": None,
    "bounds.csv": 9 * 9,
    "bounds_summary.csv": 12,
    "bounds_planar.png": None,
    "capacity.csv": 3 * 4 * 12,
    "capacity_planar.png": None,
    "tuned_heldout.csv": 8,
    "tuned_instances.csv": 8 * 10,
    "tuned_heldout.png": None,
    "tuned_failures.png": None,
}


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("studies")
    assert cli.main(["all", "--quick", "--out", str(out)]) == 0
    return out


def test_all_quick_writes_every_file(quick_run, capsys):
    for name, min_rows in EXPECTED.items():
        path = quick_run / name
        assert path.exists(), name
        if min_rows is None:
            assert path.stat().st_size > 8000, f"{name} is only {path.stat().st_size} bytes"
            assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        else:
            rows = _rows(path)
            assert len(rows) >= min_rows, f"{name}: {len(rows)} rows < {min_rows}"
            assert len(rows[0]) >= 3


def test_every_study_has_a_subcommand():
    assert set(STUDIES) == {
        "planar",
        "random",
        "offset",
        "friction",
        "two-contact",
        "transitions",
        "general",
        "peers",
        "offset-friction",
        "bounds",
        "capacity",
        "tuned",
    }
    with pytest.raises(SystemExit):
        cli.main(["nonsense", "--out", "x"])


def test_planar_flrs_never_below_the_optimum(quick_run):
    for m in (3, 4, 5):
        rows = _rows(quick_run / f"planar_m{m}.csv")
        assert len(rows) == 72
        for r in rows:
            assert r["flrs_status"] == "converged"
            assert float(r["norm_flrs"]) >= float(r["norm_optimal"]) - 1e-9, (m, r["index"])


def test_two_contact_iteration_counts_match_the_seed(quick_run):
    rows = _rows(quick_run / "two_contact.csv")
    counts = {
        f: max(int(r["iteration_seed"]) for r in rows if r["figure"] == f)
        for f in ("6.2", "6.3", "6.4")
    }
    assert counts == {"6.2": 30, "6.3": 24, "6.4": 5}  # seed sections 6.1-6.2


def test_general_flrs_never_claims_an_infeasible_instance(quick_run):
    for r in _rows(quick_run / "general.csv"):
        assert int(r["flrs_false_converged"]) == 0
        assert int(r["auto_invalid"]) == 0
        assert int(r["auto_other"]) == 0  # auto: forces or a certificate, every time


def test_yoshikawa_two_contact_reproduces_eq_2_66():
    seed = B.yoshikawa_two_contact_seed()
    np.testing.assert_allclose(seed["h_m"], [1 / 3, -0.5, 0.5], atol=1e-12)  # eq. 2.63
    np.testing.assert_allclose(seed["F_m"], [1 / 3, 0.5, 2 / 3, 0.5], atol=1e-12)  # eq. 2.64
    assert seed["h_g"] == pytest.approx(1.7338, abs=1e-4)  # eq. 2.65
    np.testing.assert_allclose(seed["forces"], [-1.4, 0.5, 2.4, 0.5], atol=1e-3)  # eq. 2.66
    # The constraint solved exactly gives Nakamura's optimum (eq. 2.52) instead.
    cons = B.yoshikawa_two_contact_consistent()
    np.testing.assert_allclose(cons["forces"], [-1.25, 0.5, 2.25, 0.5], atol=1e-12)
    f1 = cons["forces"][:2]
    assert abs(f1[1]) == pytest.approx(0.4 * -f1[0])  # contact 1 on its cone


def test_yoshikawa_three_contacts_is_admissible_and_not_below_nakamura():
    g = SEED_GRASPS[3]
    y = B.YoshikawaSQP(g, 0.0)
    Q = planar_wrenches()
    worse = 0
    for i in (3, 9, 17, 27, 45, 60):
        r = y.solve(Q[i])
        opt = exact.solve_optimal(g, Q[i]).force_norm
        assert r.min_margin > -1e-7
        assert r.norm >= opt - 1e-6
        worse += r.norm > opt + 1e-3
    assert worse >= 1  # near theta = 90 deg it deviates (seed section 7.3)
    Fm, hm, k = B.yoshikawa_manipulating_forces(g, Q[10])
    assert np.all(hm[:3] >= -1e-12)
    np.testing.assert_allclose(g.grasp_matrix @ Fm, Q[10], atol=1e-12)  # eq. 2.59
    np.testing.assert_allclose(g.grasp_matrix @ B.yoshikawa_grasping_basis(g), 0, atol=1e-12)


@pytest.mark.parametrize("i", [1, 18, 40, 63])
def test_practical_nakamura_sqp_matches_clarabel_with_shifted_cone(i):
    g = SEED_GRASPS[3]
    Q = planar_wrenches()[i]
    r = B.NakamuraSQP(g, 0.05).solve(Q)
    ref = exact.solve_clarabel(g, Q, cone_shift=0.05)
    assert ref.converged
    assert r.norm == pytest.approx(ref.force_norm, abs=1e-4)
    assert r.admissible
    np.testing.assert_allclose(g.grasp_matrix @ r.forces.ravel(), Q, atol=1e-9)


def test_pyramid_is_inside_the_cone_and_qoco_matches_the_optimum():
    g = SEED_GRASPS[5]
    Q = np.array([0.3, -0.6, 0.2, 0.1, -0.05, 0.02])
    opt = exact.solve_optimal(g, Q)
    F4, flag, _ = B.PyramidDAQP(g, 4).solve(Q)
    F8, _, _ = B.PyramidDAQP(g, 8).solve(Q)
    Fq, status, _ = B.QocoSolver(g).solve(Q)
    assert flag == 1 and status == "QOCO_SOLVED"
    for F in (F4, F8):
        assert np.min(B._true_margins(g, F)) > -1e-9
        np.testing.assert_allclose(g.grasp_matrix @ F.ravel(), Q, atol=1e-8)
    n4, n8 = np.linalg.norm(F4), np.linalg.norm(F8)
    assert n4 >= n8 - 1e-9 >= opt.force_norm - 2e-9
    assert np.linalg.norm(Fq) == pytest.approx(opt.force_norm, rel=1e-6)


def test_seed_wrenches():
    Q = planar_wrenches()
    assert Q.shape == (72, 6)
    np.testing.assert_allclose(Q[-1], [1, 0, 0, 0, 0, 0], atol=1e-12)
    assert Q[8, 0] == pytest.approx(math.cos(9 * math.pi / 36))
    assert solve(SEED_GRASPS[3], Q[0]).converged


def test_capacity_is_checked_by_the_exact_solver_and_ceilings_bound_it(quick_run):
    rows = _rows(quick_run / "capacity.csv")
    by = {}
    for r in rows:
        by.setdefault((r["m"], r["model"]), {})[r["direction"]] = float(r["capacity"])
        if r["held_below"] != "":  # every finite capacity: held just below, refused above
            assert r["held_below"] == "1" and r["refused_above"] == "1", r
    for m in ("3", "4", "5"):
        cones, two, one = (by[(m, k)] for k in ("cones", "ceiling 2 N", "ceiling 1 N"))
        assert any(math.isinf(c) for c in cones.values())  # nothing bounds a cone
        for d in two:
            if math.isinf(cones[d]):  # holdable at all: the ceilings make it finite
                assert 0.0 < one[d] < two[d] < math.inf, (m, d)
                assert one[d] == pytest.approx(two[d] / 2, rel=1e-6)  # no grip: it scales
