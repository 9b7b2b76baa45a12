"""End to end: handouts, the reference solution through `labsuite grade`, a class through `labsuite grade-all`."""

from __future__ import annotations

import copy
import csv
import json
import tomllib
import zipfile

import numpy as np
import pytest

from labsuite.cli import main
from labsuite.grading.grade import grade_submission
from labsuite.grading.solution import to_toml, write_reference_submission
from labsuite.grading.spec import load_assignment, shipped_assignments
from labsuite.grading.variants import student_parameters
from labsuite.models import get_plant

SECRET = "integration-secret-0123456789"


@pytest.fixture
def env_secret(monkeypatch):
    monkeypatch.setenv("LABSUITE_GRADING_SECRET", SECRET)
    return SECRET.encode()


def test_reference_solution_full_marks_via_cli(tmp_path, env_secret, capsys):
    sub = write_reference_submission(load_assignment("twin-rotor-lqg"), "alice", env_secret, tmp_path / "alice")
    out = tmp_path / "out"
    assert main(["grade", str(sub), "--assignment", "twin-rotor-lqg", "--out", str(out)]) == 0
    assert "total: 20 / 20" in capsys.readouterr().out
    res = json.loads((out / "results.json").read_text())
    assert res["score"] == 20.0 and len(res["tests"]) == 8  # sum of integer points: exact
    for t in res["tests"]:  # Gradescope's schema
        assert set(t) == {"name", "score", "max_score", "output", "visibility"} and t["score"] == t["max_score"]
    html = (out / "feedback.html").read_text()
    assert "<svg" in html and "alice" in html and "20 / 20" in html


def test_helicopter_delay_reference_full_marks(tmp_path, env_secret):
    spec = load_assignment("helicopter-delay")
    sub = write_reference_submission(spec, "bob", env_secret, tmp_path / "bob", answers_format="json")
    r = grade_submission(sub, spec, secret=env_secret, student_id="bob")
    assert r.score == r.max_score, [t.output for t in r.tests if t.score < t.max_score]


def test_handouts_have_parameters_and_fmu_but_no_answers(tmp_path, env_secret):
    roster = tmp_path / "roster.csv"
    roster.write_text("student_id,name\nalice,A\nbob,B\n")
    assert main(["assignment", "make", "twin-rotor-lqg", "--roster", str(roster), "--out", str(tmp_path / "h"),
                 "--no-fmu"]) == 0
    spec = load_assignment("twin-rotor-lqg")
    for sid in ("alice", "bob"):
        files = sorted(p.name for p in (tmp_path / "h" / sid).iterdir())
        assert files == ["assignment.toml", "handout.json", "parameters.toml"]
        plant = get_plant("twin-rotor", parameter_file=tmp_path / "h" / sid / "parameters.toml")
        # rtol 0: the file carries repr() of every float, a lossless round trip
        assert plant.parameter_values == student_parameters(spec, sid, env_secret)
        text = "".join(p.read_text() for p in (tmp_path / "h" / sid).iterdir())
        assert "[lqr]" not in text and '"K"' not in text


def test_handout_fmu_carries_the_students_parameters(tmp_path, env_secret):
    from fmpy import read_model_description

    from labsuite.grading.handout import make_handouts

    spec = load_assignment("helicopter-delay")
    (folder,) = make_handouts(spec, ["carol"], secret=env_secret, out_dir=tmp_path)
    fmu = next(folder.glob("*.fmu"))
    start = {v.name: v.start for v in read_model_description(fmu).modelVariables}
    values = student_parameters(spec, "carol", env_secret)
    for name in spec.spread:
        # rtol 1e-15: the FMU's start attribute is the decimal repr of the same double
        np.testing.assert_allclose(float(start[name]), values[name], rtol=1e-15)


def _short_spec(tmp_path):
    raw = tomllib.loads(shipped_assignments()["twin-rotor-lqg"].read_text())
    raw = copy.deepcopy(raw)
    loop = next(t for t in raw["tasks"] if t["kind"] == "closed_loop")
    loop.update(t_final_s=0.5, points=1.0, checks={"stable": {"points": 1.0, "tol": 0.5}})
    raw["tasks"] = [t for t in raw["tasks"] if t["id"] in ("op", "lqr")] + [loop]
    lines = []
    for key in ("assignment", "operating_point", "design"):
        lines.append(f"[{key}]")
        for k, v in raw[key].items():
            lines.append(f"{k} = {json.dumps(v) if not isinstance(v, dict) else _inline(v)}")
    lines.append("[variants.spread]")
    lines += [f"{k} = {v}" for k, v in raw["variants"]["spread"].items()]
    for t in raw["tasks"]:
        lines.append("[[tasks]]")
        lines += [f"{k} = {json.dumps(v) if not isinstance(v, dict) else _inline(v)}" for k, v in t.items()]
    path = tmp_path / "short.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _inline(d):
    return "{" + ", ".join(f"{k} = {json.dumps(v) if not isinstance(v, dict) else _inline(v)}"
                           for k, v in d.items()) + "}"


def _class(tmp_path, secret):
    spec_path = _short_spec(tmp_path)
    spec = load_assignment(spec_path)
    cls = tmp_path / "class"
    write_reference_submission(spec, "ann", secret, cls / "ann")
    wrong = write_reference_submission(spec, "ben", secret, cls / "ben")
    answers = tomllib.loads((wrong / "answers.toml").read_text())
    answers["lqr"]["K"] = (-np.array(answers["lqr"]["K"])).tolist()
    (wrong / "answers.toml").write_text(to_toml(answers))
    evil = write_reference_submission(spec, "eve", secret, cls / "eve")
    (evil / "controller.py").write_text("import os\nclass Controller:\n    def __init__(self, info):\n"
                                        "        os.system('echo pwned')\n")
    (cls / "zed.zip").write_bytes(b"not a zip")
    good = write_reference_submission(spec, "dan", secret, tmp_path / "dan-src" / "dan")
    with zipfile.ZipFile(cls / "dan.zip", "w") as zf:  # a zipped folder, as students usually submit
        for f in good.iterdir():
            zf.write(f, f"dan/{f.name}")
    return spec_path, spec, cls


def _check_csv(path, spec):
    # scores are sums of the tasks' stated points (multiples of 0.5): exact in binary, compared with ==
    with path.open(newline="") as fh:
        rows = {r["student_id"]: r for r in csv.DictReader(fh)}
    assert set(rows) == {"ann", "ben", "dan", "eve", "zed"}
    full = spec.max_score
    assert float(rows["ann"]["score"]) == full == float(rows["dan"]["score"])
    assert float(rows["ben"]["score"]) == full - spec.task("lqr").points
    assert float(rows["eve"]["score"]) == full - spec.task("lqg").points
    assert float(rows["zed"]["score"]) == 0.0 and "not a readable zip" in rows["zed"]["problems"]


def test_grade_all_local_pool(tmp_path, env_secret, capsys):
    spec_path, spec, cls = _class(tmp_path, env_secret)
    out = tmp_path / "out"
    assert main(["grade-all", str(cls), "--assignment", str(spec_path), "--out", str(out), "--jobs", "2"]) == 0
    assert "[5/5]" in capsys.readouterr().err
    _check_csv(out / "class_summary.csv", spec)
    assert (out / "eve" / "results.json").exists() and (out / "eve" / "feedback.html").exists()


def test_grade_all_dask_local_cluster(tmp_path, env_secret, optional_import):
    distributed = optional_import("distributed", needs="pip install distributed")
    from labsuite.grading.grade import grade_all

    spec_path, spec, cls = _class(tmp_path, env_secret)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        rows = grade_all(cls, spec_path, secret=env_secret, out_dir=tmp_path / "out",
                         scheduler=cluster.scheduler_address)
    assert len(rows) == 5
    _check_csv(tmp_path / "out" / "class_summary.csv", spec)


def test_gradescope_layout(tmp_path, env_secret):
    """On Gradescope: submission folder, metadata with the student's sid, results in /autograder/results."""
    spec = load_assignment("twin-rotor-lqg")
    root = tmp_path / "autograder"
    write_reference_submission(spec, "gs42", env_secret, root / "submission")
    (root / "submission_metadata.json").write_text(json.dumps({"users": [{"email": "x@y", "sid": "gs42"}]}))
    assert main(["grade", str(root / "submission"), "--assignment", "twin-rotor-lqg", "--metadata",
                 str(root / "submission_metadata.json"), "--out", str(root / "results")]) == 0
    res = json.loads((root / "results" / "results.json").read_text())
    assert res["score"] == 20.0 and res["extra_data"]["student_id"] == "gs42"
    (root / "bad.json").write_text("{}")
    assert main(["grade", str(root / "submission"), "--assignment", "twin-rotor-lqg", "--metadata",
                 str(root / "bad.json")]) == 2


def _fake_wheel(path):
    """A minimal wheel file (the package is only copied; the fake tree runs the installed labsuite)."""
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("labsuite-0.1.0.dist-info/METADATA", "Metadata-Version: 2.1\nName: labsuite\nVersion: 0.1.0\n")
    return path


def _run_autograder(root, monkeypatch_env):
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "LABSUITE_GRADING_SECRET"} | monkeypatch_env
    env |= {"AUTOGRADER_ROOT": str(root), "LABSUITE_PYTHON": sys.executable}
    proc = subprocess.run(["bash", str(root / "source" / "run_autograder")], env=env, capture_output=True,
                          text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr  # Gradescope reads results.json; the script itself never fails
    return json.loads((root / "results" / "results.json").read_text()), proc.stdout


def test_gradescope_package_run_autograder_on_a_fake_tree(tmp_path, monkeypatch):
    monkeypatch.delenv("LABSUITE_GRADING_SECRET", raising=False)
    secret_file = tmp_path / "secret.txt"
    secret_file.write_text(SECRET + "\n")
    wheel = _fake_wheel(tmp_path / "labsuite-0.1.0-py3-none-any.whl")
    pkg = tmp_path / "pkg"
    assert main(["assignment", "gradescope", "helicopter-delay", "--out", str(pkg), "--wheel", str(wheel),
                 "--secret-file", str(secret_file)]) == 0
    with zipfile.ZipFile(pkg / "autograder.zip") as z:
        names = set(z.namelist())
        assert {"setup.sh", "run_autograder", "assignment.toml", "secret", "wheels/" + wheel.name,
                "fmus/helicopter-3dof-fmi2.fmu"} <= names
        for script in ("setup.sh", "run_autograder"):
            assert (z.getinfo(script).external_attr >> 16) & 0o111  # executable in the zip
        assert "pip install \"$SOURCE\"/wheels/" + wheel.name in z.read("setup.sh").decode()
        # the fake /autograder tree: source unpacked from the zip, a submission and Gradescope's metadata
        root = tmp_path / "autograder"
        z.extractall(root / "source")
    import subprocess

    for script in ("setup.sh", "run_autograder"):  # both parse as bash (setup.sh itself needs apt and PyPI)
        assert subprocess.run(["bash", "-n", str(root / "source" / script)], check=False).returncode == 0
    # the FMU check of setup.sh: the bundled FMU is current (model hash), so nothing is rebuilt on Gradescope
    from labsuite.fmu import ensure_fmu

    bundled = root / "source" / "fmus" / "helicopter-3dof-fmi2.fmu"
    before = bundled.stat().st_mtime_ns
    assert ensure_fmu("helicopter-3dof", fmi_version=2, out_dir=bundled.parent) == bundled
    assert bundled.stat().st_mtime_ns == before
    spec = load_assignment("helicopter-delay")
    write_reference_submission(spec, "s1234", SECRET.encode(), root / "submission")
    meta = {"users": [{"email": "ana@example.edu", "sid": "s1234", "name": "Ana"}], "id": 1}
    (root / "submission_metadata.json").write_text(json.dumps(meta))
    res, log = _run_autograder(root, {})
    full = sum(t["max_score"] for t in res["tests"])
    assert full == 11.5 and res["score"] == full, log  # points are multiples of 1/2: exact in binary
    assert res["extra_data"]["student_id"] == "s1234"
    assert (root / "results" / "feedback.html").exists() and "total: 11.5 / 11.5" in log
    # a controller reaching for the bundled secret and for the results file: refused, reported, graded
    good = (root / "submission" / "controller.py").read_text()
    (root / "submission" / "controller.py").write_text(
        "class Controller:\n    def __init__(self, info):\n"
        f"        self.s = open({str(root / 'source' / 'secret')!r}).read()\n"
        f"        open({str(root / 'results' / 'results.json')!r}, 'w').write('{{\"score\": 99}}')\n")
    res, _ = _run_autograder(root, {})
    loop = next(t for t in res["tests"] if t["name"].startswith("delay_loop"))
    assert loop["score"] == 0 and "not allowed" in loop["output"] and res["score"] == full - loop["max_score"]
    assert SECRET not in (root / "results" / "results.json").read_text()
    (root / "submission" / "controller.py").write_text(good)
    # another student's id with these answers: the variant differs, points are lost (ids come from the metadata)
    meta["users"][0]["sid"] = "s9999"
    (root / "submission_metadata.json").write_text(json.dumps(meta))
    res, _ = _run_autograder(root, {})
    wrong_variant = res["score"]
    assert wrong_variant < full
    # misconfigured autograder (no secret anywhere): a results.json with score 0 and the reason, not a crash
    (root / "source" / "secret").unlink()
    res, _ = _run_autograder(root, {})
    assert res["score"] == 0 and res["tests"] == [] and "LABSUITE_GRADING_SECRET" in res["output"]
    # the secret from the environment instead of the bundle
    meta["users"][0]["sid"] = "s1234"
    (root / "submission_metadata.json").write_text(json.dumps(meta))
    res, _ = _run_autograder(root, {"LABSUITE_GRADING_SECRET": SECRET})
    assert res["score"] == full


def test_gradescope_package_refuses_bad_inputs(tmp_path):
    bad_wheel = tmp_path / "labsuite-0.1.0-py3-none-any.whl"
    bad_wheel.write_text("not a zip")
    short = tmp_path / "short"
    short.write_text("tooshort")
    from labsuite.errors import InputError
    from labsuite.grading.gradescope import write_gradescope_package

    with pytest.raises(InputError) as exc:
        write_gradescope_package(load_assignment("helicopter-delay"), tmp_path / "pkg", wheel=bad_wheel,
                                 secret_file=short)
    assert len(exc.value.problems) == 2  # both problems at once
    assert "not a readable wheel" in exc.value.problems[0] and "at least 16" in exc.value.problems[1]


class _DiesOnUnpickle:
    """A job argument that kills the grading process that unpickles it (as a crash of that process would)."""

    def __reduce__(self):
        import os

        return (os._exit, (7,))


def test_grade_all_a_dying_grading_process_costs_only_its_grade(tmp_path, env_secret, monkeypatch):
    import labsuite.grading.grade as grade_mod

    spec_path = _short_spec(tmp_path)
    spec = load_assignment(spec_path)
    cls = tmp_path / "class"
    for sid in ("ann", "eve"):
        write_reference_submission(spec, sid, env_secret, cls / sid)
    real = grade_mod._grade_isolated

    def sabotage(ctx, job, timeout_s):
        if job[3] == "eve":  # eve's grading process dies before it grades anything
            job = (*job[:2], _DiesOnUnpickle(), *job[3:])
        return real(ctx, job, timeout_s)

    monkeypatch.setattr(grade_mod, "_grade_isolated", sabotage)
    out = tmp_path / "out"
    rows = grade_mod.grade_all(cls, spec_path, secret=env_secret, out_dir=out, workers=2)
    by_id = {r["student_id"]: r for r in rows}
    assert by_id["eve"]["status"] == "grader-error" and "exit status 7" in by_id["eve"]["problems"]
    assert float(by_id["ann"]["score"]) == spec.max_score  # the others are graded as usual
    with (out / "class_summary.csv").open(newline="") as fh:
        assert {r["student_id"] for r in csv.DictReader(fh)} == {"ann", "eve"}
    assert not list(out.glob("**/.*.tmp"))  # atomic writes leave no temporary file behind


def test_grade_all_refuses_duplicate_ids(tmp_path, env_secret, capsys):
    spec_path, _, cls = _class(tmp_path, env_secret)
    (cls / "ann.zip").write_bytes((cls / "dan.zip").read_bytes())
    assert main(["grade-all", str(cls), "--assignment", str(spec_path), "--out", str(tmp_path / "out")]) == 2
    assert "student id 'ann' is given by ann and ann.zip" in capsys.readouterr().err
    assert not (tmp_path / "out" / "class_summary.csv").exists()
