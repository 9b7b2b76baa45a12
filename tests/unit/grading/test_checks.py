"""Known-wrong answers lose exactly the expected points; malformed fields give a specific line and zero."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from labsuite.grading.checks import grade_numeric, verify_delay_certificate
from labsuite.grading.reference import compute_reference
from labsuite.grading.solution import reference_answers
from labsuite.grading.spec import load_assignment
from labsuite.grading.variants import student_parameters


@pytest.fixture(scope="module")
def twin(twin_numeric, secret):
    ref = compute_reference(twin_numeric, student_parameters(twin_numeric, "s007", secret))
    return twin_numeric, ref, reference_answers(twin_numeric, ref)


def _score(spec, ref, answers):
    out = {}
    for t in spec.tasks:
        out[t.id] = grade_numeric(t, answers.get(t.id), ref, spec)
    return out


def test_reference_answers_full_marks(twin):
    spec, ref, ans = twin
    scores = _score(spec, ref, ans)
    assert {k: v[0] for k, v in scores.items()} == {t.id: t.points for t in spec.tasks}


def _wrong(ans, task, field, fn):
    a = copy.deepcopy(ans)
    a[task][field] = fn(a[task][field])
    return a


@pytest.mark.parametrize(("task", "field", "mutate", "lost", "fragment"), [
    # another student's / the nominal numbers: the operating point with +1 % in the main rotor speed
    ("op", "x0", lambda x: [v * 1.01 if i == 4 else v for i, v in enumerate(x)], 2.0, "x0.w_phi"),
    ("A", "A", lambda A: [[v * 1.01 if (i, j) == (1, 4) else v for j, v in enumerate(r)] for i, r in enumerate(A)],
     2.0, "A[dphi, w_phi]"),
    ("B", "B", lambda B: [list(reversed(r)) for r in B], 1.0, "B["),
    ("ranks", "obsv_rank", lambda r: 8, 1.0, "obsv_rank = 8: not correct"),
    ("ranks", "unobservable_modes", lambda m: [], 1.0, "the set of 0 eigenvalues you gave is not the right one"),
    ("lqr", "K", lambda K: (-np.array(K)).tolist(), 3.0, "u = -K x"),
    ("lqr", "K", lambda K: (1.1 * np.array(K)).tolist(), 3.0, "excess cost"),
    ("cost", "J", lambda J: J * 1.01, 1.0, "wrong"),
    ("kalman", "L", lambda L: (0.5 * np.array(L)).tolist(), 3.0, "excess error variance"),
])
def test_known_wrong_answers_lose_exact_points(twin, task, field, mutate, lost, fragment):
    spec, ref, ans = twin
    scores = _score(spec, ref, _wrong(ans, task, field, mutate))
    total = sum(v[0] for v in scores.values())
    # exact: scores are sums of the tasks' stated points (no floating tolerance needed beyond 1e-12)
    assert total == pytest.approx(spec.max_score - lost, abs=1e-12)
    assert fragment in "\n".join(scores[task][1])


@pytest.mark.parametrize(("task", "field", "value", "fragment"), [
    ("op", "x0", [1.0, 2.0], "wrong length, expected 8 numbers, got 2"),
    ("op", "x0", [math.nan] * 8, "x0[0]: nan is not a finite number"),
    ("op", "u0", "4.7", "expected a list of 2 numbers"),
    ("A", "A", [[1.0] * 8] * 7, "wrong shape, expected 8 x 8"),
    ("A", "A", [["a"] * 8] * 8, "expected a number, got str"),
    ("lqr", "K", [[1.0, 2.0]], "wrong shape, expected 2 x 8"),
    ("cost", "J", math.inf, "inf is not a finite number"),
    ("ranks", "ctrb_rank", 7.5, "expected an integer"),
    ("ranks", "unobservable_modes", [[1.0, 2.0, 3.0]], "written [re, im]"),
])
def test_malformed_fields_specific_line_and_zero(twin, task, field, value, fragment):
    spec, ref, ans = twin
    a = copy.deepcopy(ans)
    a[task][field] = value
    score, lines = grade_numeric(spec.task(task), a[task], ref, spec)
    assert score == 0.0
    assert fragment in lines[0]


def test_missing_field_and_missing_task(twin):
    spec, ref, ans = twin
    a = copy.deepcopy(ans)
    del a["lqr"]["K"]
    assert grade_numeric(spec.task("lqr"), a["lqr"], ref, spec) == (0.0, ["missing field 'K'; 0 points for this task"])
    score, lines = grade_numeric(spec.task("lqr"), None, ref, spec)
    assert score == 0.0 and "expected a table [lqr]" in lines[0]


def test_delay_certificate_reverified(secret):
    spec = load_assignment("helicopter-delay")
    ref = compute_reference(spec, student_parameters(spec, "s003", secret))
    ans = reference_answers(spec, ref)["lmi"]
    task = spec.task("lmi")
    assert grade_numeric(task, ans, ref, spec)[0] == task.points
    d = spec.design
    K0, K1, P, Q = (np.array(ans[k]) for k in ("K0", "K1", "P", "Q"))
    # the certificate belongs to the gains: another (scaled) gain with the same P, Q must fail (8 x 8 LMI)
    ok, _ = verify_delay_certificate(ref["A_hat"], ref["B_hat"], 3.0 * K0, K1, P, Q, sigma=d["sigma"], h_s=d["h_s"],
                                     eig_tol=1e-9)
    assert not ok
    # mu below the bound (16): loses exactly the mu quarter
    wrong = dict(ans, mu=0.5 * ans["mu"])
    score, lines = grade_numeric(task, wrong, ref, spec)
    # abs 1e-12: 0.75 * 4 points is exact in binary; the tolerance only guards the formatting of the sum
    assert score == pytest.approx(0.75 * task.points, abs=1e-12)
    assert "below the bound" in lines[-1]
    # a valid but needlessly large mu: loses the mu quarter
    score, lines = grade_numeric(task, dict(ans, mu=1.2), ref, spec)
    assert score == pytest.approx(0.75 * task.points, abs=1e-12) and "exceeds" in lines[-1]
    # an indefinite P: zero, with the reason
    bad = dict(ans, P=(-P).tolist())
    score, lines = grade_numeric(task, bad, ref, spec)
    assert score == 0.0 and "not positive definite" in lines[0]
    # mu bound of the reference design reproduces the paper's reported mu = 0.49 (variant within 5 %):
    lam = np.linalg.eigvalsh(P)
    mu_bound = d["gamma"] * lam[-1] / (d["sigma"] * lam[0])
    assert 0.4 < mu_bound < 0.6


def test_numerically_ambiguous_mode_accepted_either_way(twin):
    """At hover the main-motor current mode is visible in phi only at ~1e-11 (balanced): counting it as
    unobservable (rank 5, three modes) is accepted, one more lost mode (rank 4) is not."""
    spec, ref, ans = twin
    amb = ref["ambiguous_unobservable_modes"]
    assert len(amb) == 1 and amb[0].real < -8000
    a = copy.deepcopy(ans)
    a["ranks"]["obsv_rank"] = 5
    a["ranks"]["unobservable_modes"] = a["ranks"]["unobservable_modes"] + [float(amb[0].real)]
    score, lines = grade_numeric(spec.task("ranks"), a["ranks"], ref, spec)
    assert score == spec.task("ranks").points
    assert "ambiguous" in lines[1] and "ambiguous" in lines[2]
    a["ranks"]["obsv_rank"] = 4
    score, _ = grade_numeric(spec.task("ranks"), a["ranks"], ref, spec)
    # abs 1e-12: two thirds of the points, a sum of two rounded thirds
    assert score == pytest.approx(2 * spec.task("ranks").points / 3, abs=1e-12)


def test_optional_riccati_solution_checked_by_residual(twin):
    spec, ref, ans = twin
    a = copy.deepcopy(ans)
    a["lqr"]["P"] = ref["P"].tolist()
    score, lines = grade_numeric(spec.task("lqr"), a["lqr"], ref, spec)
    assert score == spec.task("lqr").points and "Riccati residual" in lines[-1]
    a["lqr"]["P"] = (1.05 * ref["P"]).tolist()
    score, lines = grade_numeric(spec.task("lqr"), a["lqr"], ref, spec)
    assert score == 0.0 and "must be <=" in lines[-1]


def test_feedback_reveals_reference_values_only_when_allowed(twin):
    import dataclasses

    spec, ref, ans = twin
    a = _wrong(ans, "cost", "J", lambda J: J * 1.01)
    a = _wrong(a, "op", "x0", lambda x: [v * 1.01 if i == 4 else v for i, v in enumerate(x)])
    a = _wrong(a, "ranks", "obsv_rank", lambda r: 8)
    hidden = "\n".join("\n".join(v[1]) for v in _score(spec, ref, a).values())
    for value in (f"{ref['J']:.6g}", f"{ref['x0'][4]:.6g}", "expected 6"):
        assert value not in hidden
    shown = "\n".join("\n".join(v[1]) for v in _score(dataclasses.replace(spec, reveal_expected=True), ref, a).values())
    for value in (f"{ref['J']:.6g}", f"{ref['x0'][4]:.6g}", "expected 6"):
        assert value in shown


def test_feedback_band_by_default_relative_errors_only_when_asked(twin):
    import dataclasses

    spec, ref, ans = twin
    a = _wrong(ans, "cost", "J", lambda J: J * 1.01)
    a = _wrong(a, "op", "x0", lambda x: [v * 1.01 if i == 4 else v for i, v in enumerate(x)])
    a = _wrong(a, "A", "A", lambda A: [[v * 1.01 for v in row] for row in A])
    band = "\n".join("\n".join(v[1]) for v in _score(spec, ref, a).values())
    assert "off by" not in band and "relative error 1" not in band and "outside the band" in band
    assert "check x0: f(x0, u0) = 0" in band  # what to check instead of how far
    detail = dataclasses.replace(spec, feedback="relative-error")
    shown = "\n".join("\n".join(v[1]) for v in _score(detail, ref, a).values())
    assert "off by 1.00e-02 relative" in shown and "relative error 1.00e-02 > rtol" in shown, shown
