"""The sandbox's set-up: fail closed without isolation, the unsafe mode is recorded, distinct uids, labsuite
hidden unless allowed, the seccomp program."""

from __future__ import annotations

import json
import struct
import textwrap

import pytest

import labsuite.grading.grade as grade_mod
import labsuite.grading.sandbox as sb
from labsuite.cli import main
from labsuite.grading.grade import grade_submission
from labsuite.grading.seccomp import DENIED, sandbox_filter
from labsuite.grading.solution import write_reference_submission

NO_SANDBOX = sb.Isolation(False, "none", "test: bubblewrap is not installed (apt-get install bubblewrap)")
FAST = sb.SandboxLimits(cpu_s=5, wall_s=10, step_wall_s=1.0, init_wall_s=4.0)
needs_sandbox = pytest.mark.skipif(not sb.isolation_status().available,
                                   reason=f"the OS sandbox is unavailable here: {sb.isolation_status().problem}")


@pytest.fixture
def no_sandbox(monkeypatch):
    monkeypatch.setattr(sb, "isolation_status", lambda: NO_SANDBOX)
    monkeypatch.setattr(grade_mod, "isolation_status", lambda: NO_SANDBOX)


def test_fail_closed_numbers_graded_code_not_run(no_sandbox, twin_short, secret, tmp_path):
    sub = write_reference_submission(twin_short, "s009", secret, tmp_path / "sub")
    (sub / "controller.py").write_text(f"open({str(tmp_path / 'RAN')!r}, 'w')\n" + (sub / "controller.py").read_text())
    r = grade_submission(sub, twin_short, secret=secret, student_id="s009", out_dir=tmp_path / "out", limits=FAST)
    scores = {t.task_id: t for t in r.tests}
    assert scores["op"].score == 2.0 and scores["lqg"].score == 0.0  # stated points: exact
    assert scores["lqg"].output.startswith("NOT GRADED") and "apt-get install bubblewrap" in scores["lqg"].output
    assert not (tmp_path / "RAN").exists()  # the student's code never ran
    extra = json.loads((tmp_path / "out" / "results.json").read_text())["extra_data"]
    assert extra["not_graded"] == ["lqg"] and extra["unsafe_no_isolation"] is False


def test_fail_closed_cli_exit_status_and_message(no_sandbox, secret, tmp_path, monkeypatch, capsys):
    from labsuite.grading.spec import load_assignment

    monkeypatch.setenv("LABSUITE_GRADING_SECRET", secret.decode())
    sub = write_reference_submission(load_assignment("twin-rotor-lqg"), "s009", secret, tmp_path / "sub")
    assert main(["grade", str(sub), "--assignment", "twin-rotor-lqg", "--student", "s009", "--out",
                 str(tmp_path / "out")]) == 3
    err = capsys.readouterr().err
    assert "tasks lqg were NOT graded" in err and "apt-get install bubblewrap" in err
    res = json.loads((tmp_path / "out" / "results.json").read_text())
    assert res["score"] == 15.0 and "NOT graded" in res["output"]  # 20 points minus the 5 of the closed loop


def test_unsafe_mode_runs_and_is_recorded(no_sandbox, twin_short, secret, tmp_path):
    sub = write_reference_submission(twin_short, "s009", secret, tmp_path / "sub")
    lim = sb.SandboxLimits(**{**FAST.__dict__, "unsafe_no_isolation": True})
    r = grade_submission(sub, twin_short, secret=secret, student_id="s009", out_dir=tmp_path / "out", limits=lim)
    assert r.score == r.max_score
    res = json.loads((tmp_path / "out" / "results.json").read_text())
    assert res["extra_data"]["unsafe_no_isolation"] is True and res["extra_data"]["isolation"].startswith("UNSAFE")
    assert "WITHOUT operating-system isolation" in res["output"]
    assert "UNSAFE" in (tmp_path / "out" / "feedback.html").read_text()


def test_probe_explains_what_to_install(monkeypatch):
    monkeypatch.setattr(sb.shutil, "which", lambda name, path=None: None)
    iso = sb.isolation_status.__wrapped__()
    assert not iso.available and "apt-get install bubblewrap" in iso.problem and "--unsafe-no-isolation" in iso.problem


def test_seccomp_program_shape():
    prog = sandbox_filter("x86_64")
    # 5 header/x32 + one jump per denied call + 3 (clone3, clone, ioctl) + allow + 3 clone + 4 ioctl + 3 returns
    assert len(prog) % 8 == 0 and len(prog) // 8 == len(DENIED) + 19
    code, jt, jf, k = struct.unpack("=HBBI", prog[:8])
    assert (code, k) == (0x20, 4)  # load the architecture first
    assert sandbox_filter("aarch64") is not None and sandbox_filter("riscv64") is None


def _session_report(tmp_path, body: str, limits) -> str:
    ctrl = tmp_path / "controller.py"
    ctrl.write_text("import os, sys\n" + textwrap.dedent(body) + "\nclass Controller:\n"
                    "    def __init__(self, info): raise RuntimeError('REPORT ' + REPORT)\n")
    with sb.ControllerSession(ctrl, controls=["u"], limits=limits) as s:
        with pytest.raises(sb.ControllerFailure) as exc:
            s.init({})
        return str(exc.value), s.uid


@needs_sandbox
def test_distinct_unprivileged_uid_per_sandbox(tmp_path):
    ctrl = tmp_path / "controller.py"
    ctrl.write_text("class Controller:\n    def __init__(self, info): pass\n"
                    "    def step(self, t_s, y): return {'u': 0}\n")
    with sb.ControllerSession(ctrl, controls=["u"], limits=FAST) as a, \
            sb.ControllerSession(ctrl, controls=["u"], limits=FAST) as b:
        a.init({})
        b.init({})
        if sb.isolation_status().mode == "root":
            assert a.uid != b.uid and all(sb.UID_BASE <= u < sb.UID_BASE + (1 << 20) for u in (a.uid, b.uid))
            assert sb.sandbox_processes(a.uid) and sb.sandbox_processes(b.uid)
    if sb.isolation_status().mode == "root":
        assert sb.sandbox_processes(a.uid) == [] and sb.sandbox_processes(b.uid) == []
    msg, _ = _session_report(tmp_path, "REPORT = f'uid={os.getuid()} gid={os.getgid()}'", FAST)
    uid = int(msg.split("uid=")[1].split()[0])
    assert uid >= sb.UID_BASE  # never root inside either


@needs_sandbox
def test_labsuite_hidden_unless_the_assignment_allows_it(tmp_path):
    body = ("try:\n    import labsuite\n    REPORT = 'imported'\nexcept ImportError as e:\n"
            "    REPORT = type(e).__name__\n")
    hidden, _ = _session_report(tmp_path, body, FAST)
    assert "REPORT ModuleNotFoundError" in hidden
    shown, _ = _session_report(tmp_path, body, sb.SandboxLimits(**{**FAST.__dict__, "expose_labsuite": True}))
    assert "REPORT imported" in shown


def test_assignment_options_validated(twin_raw):
    import copy

    from labsuite.errors import InputError
    from labsuite.grading.spec import parse_assignment

    raw = copy.deepcopy(twin_raw)
    raw["assignment"] |= {"feedback": "everything", "labsuite_in_sandbox": "yes"}
    with pytest.raises(InputError) as exc:
        parse_assignment(raw, source="x.toml")
    assert any("'feedback' = 'everything'" in p for p in exc.value.problems)
    assert any("'labsuite_in_sandbox' must be true or false" in p for p in exc.value.problems)
    raw["assignment"] |= {"feedback": "relative-error", "labsuite_in_sandbox": True}
    spec = parse_assignment(raw, source="x.toml")
    assert spec.feedback == "relative-error" and spec.labsuite_in_sandbox


def test_cli_flag_is_kebab_case():
    from labsuite.cli import build_parser
    from labsuite.grading.commands import _limits

    for cmd in (["grade", "sub"], ["grade-all", "dir", "--out", "o"]):
        args = build_parser().parse_args([*cmd, "--assignment", "a", "--unsafe-no-isolation"])
        assert _limits(args).unsafe_no_isolation is True
