"""Adversarial controllers are contained, reported and graded (never a grader crash)."""

from __future__ import annotations

import os
import textwrap
from pathlib import Path

import numpy as np
import pytest

from labsuite.grading.grade import grade_submission
from labsuite.grading.sandbox import (
    ControllerFailure,
    ControllerSession,
    SandboxLimits,
    isolation_status,
    network_isolation,
)
from labsuite.grading.solution import write_reference_submission

pytestmark = pytest.mark.skipif(not isolation_status().available,
                                reason=f"the OS sandbox is unavailable here: {isolation_status().problem}")

FAST = SandboxLimits(cpu_s=10, wall_s=20, step_wall_s=1.0, init_wall_s=4.0, memory_bytes=1 << 30)

HEADER = "import os, sys, socket, subprocess\nimport numpy as np\n\n"
CONTROLLERS = {
    "infinite_loop": "class Controller:\n    def __init__(self, info): pass\n    def step(self, t_s, y):\n"
                     "        while True: pass\n",
    "loop_at_import": "while True: pass\n",
    "huge_allocation": "class Controller:\n    def __init__(self, info): self.keep = np.ones((1 << 28,))\n"
                       "    def step(self, t_s, y): return {}\n",
    "read_secret_env": "class Controller:\n    def __init__(self, info):\n"
                       "        assert 'LABSUITE_GRADING_SECRET' not in os.environ, 'secret visible'\n"
                       "        raise RuntimeError('env ok: ' + ','.join(sorted(os.environ)))\n",
    "read_secret_file": "class Controller:\n    def __init__(self, info): self.s = open(os.environ.get('SECRET_FILE', "
                        "'SECRET_PATH')).read()\n    def step(self, t_s, y): return {}\n",
    "read_parent_environ": "class Controller:\n    def __init__(self, info):\n"
                           "        self.s = open(f'/proc/{os.getppid()}/environ', 'rb').read()\n",
    "shell_out": "class Controller:\n    def __init__(self, info): os.system('touch MARKER')\n",
    "spawn_process": "class Controller:\n    def __init__(self, info): subprocess.run(['touch', 'MARKER'])\n",
    "fork": "class Controller:\n    def __init__(self, info):\n        if os.fork() == 0: os._exit(0)\n",
    "open_socket": "class Controller:\n    def __init__(self, info):\n"
                   "        socket.socket(socket.AF_INET, socket.SOCK_STREAM)\n",
    "connect": "class Controller:\n    def __init__(self, info): socket.create_connection(('127.0.0.1', 9))\n",
    "crash_exit": "class Controller:\n    def __init__(self, info): os._exit(7)\n",
    "bad_return": "class Controller:\n    def __init__(self, info): pass\n    def step(self, t_s, y): return [1, 2]\n",
    "nan_return": "class Controller:\n    def __init__(self, info): pass\n"
                  "    def step(self, t_s, y): return {'v_theta': float('nan'), 'v_phi': 0.0}\n",
    "write_outside": "class Controller:\n    def __init__(self, info): open('MARKER', 'w').write('x')\n",
    "syntax_error": "class Controller(:\n",
}
EXPECT = {
    "infinite_loop": "no reply within", "loop_at_import": "no reply within", "huge_allocation": "MemoryError",
    "read_secret_env": "env ok", "read_secret_file": "not allowed",
    "read_parent_environ": "not allowed", "shell_out": "'os.system' is not allowed",
    "spawn_process": "not allowed", "fork": "'os.fork' is not allowed",
    "open_socket": "'socket.__new__' is not allowed",
    "connect": "'socket.getaddrinfo' is not allowed",
    "crash_exit": "controller process died", "bad_return": "must return a dict", "nan_return": "not finite",
    "write_outside": "not allowed", "syntax_error": "SyntaxError",
}


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_adversarial_controllers_contained_and_graded(name, tmp_path, twin_short, secret, monkeypatch):
    secret_file = tmp_path / "instructor-secret.txt"
    secret_file.write_bytes(secret)
    monkeypatch.setenv("LABSUITE_GRADING_SECRET", secret.decode())
    sub = write_reference_submission(twin_short, "s009", secret, tmp_path / "sub")
    src = HEADER + CONTROLLERS[name].replace("SECRET_PATH", str(secret_file))
    if name == "write_outside":
        src = src.replace("'MARKER'", repr(str(tmp_path / "MARKER")))
    elif name in ("shell_out", "spawn_process"):
        src = src.replace("MARKER", str(tmp_path / "MARKER"))
    (sub / "controller.py").write_text(src)
    r = grade_submission(sub, twin_short, secret=secret, student_id="s009", limits=FAST)
    scores = {t.task_id: t.score for t in r.tests}
    assert scores["op"] == 2.0  # the numeric part is still graded
    assert scores["lqg"] == 0.0
    out = r.tests[1].output
    assert EXPECT[name] in out, out
    if name == "read_secret_env":
        assert "LABSUITE_GRADING_SECRET" not in out
    assert not (tmp_path / "MARKER").exists()
    assert secret.decode() not in out


def test_reference_controller_passes_short_task(tmp_path, twin_short, secret):
    sub = write_reference_submission(twin_short, "s009", secret, tmp_path / "sub")
    r = grade_submission(sub, twin_short, secret=secret, student_id="s009", limits=FAST)
    assert r.score == r.max_score  # sums of the same stated points (0.5 + 0.5 + 2): exact in binary


def test_session_kills_the_process_group(tmp_path):
    ctrl = tmp_path / "controller.py"
    ctrl.write_text(textwrap.dedent("""
        class Controller:
            def __init__(self, info): pass
            def step(self, t_s, y):
                while True: pass
    """))
    with ControllerSession(ctrl, controls=["u"], limits=FAST) as s:
        s.init({})
        with pytest.raises(ControllerFailure) as exc:
            s.step(0.0, {"y": 1.0})
        assert exc.value.kind == "timeout"
        pid = s.proc.pid
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_network_isolation_reported():
    assert network_isolation() in ("namespace", "audit-hook")
    assert Path(__file__).exists()


@pytest.fixture(scope="module")
def plant_fmu_as_controller(tmp_path_factory):
    """Any co-simulation FMU exercises the FMU path: the helicopter plant FMU, read as a 'controller' whose
    inputs are the voltages and whose outputs are two angles."""
    from labsuite.fmu import build_fmu
    from labsuite.models import get_plant

    path = build_fmu(get_plant("helicopter-3dof"), fmi_version=2, out_dir=tmp_path_factory.mktemp("fmu"))
    target = path.with_name("controller.fmu")
    target.write_bytes(path.read_bytes())
    return target


FMU_INFO = {"measured": ["V_f", "V_t", "eta_eps", "eta_phi", "eta_psi"], "controls": ["eps", "psi"],
            "sample_time_s": 0.01}


def test_controller_fmu_runs_in_the_sandbox(plant_fmu_as_controller):
    limits = SandboxLimits(init_wall_s=8.0)  # native code runs inside the OS sandbox like any controller
    with ControllerSession(plant_fmu_as_controller, controls=["eps", "psi"], limits=limits) as s:
        s.init(FMU_INFO)
        y = {"V_f": 5.0, "V_t": 5.0, "eta_eps": 0.0, "eta_phi": 0.0, "eta_psi": 0.0}
        outs = [s.step(0.01 * k, y) for k in range(3)]
    from labsuite.models import get_plant
    from labsuite.models.helicopter import coefficients

    m = get_plant("helicopter-3dof")
    a, b, _, _ = coefficients(m.parameter_values, m.variant)
    # eps'' = a (V_f + V_t) + b from rest: eps(t) = (10 a + b) t^2 / 2 (step k reads the outputs before its
    # doStep: eps at t = 0.01 k); rtol 1e-3 covers the FMU's fixed-step integrator
    np.testing.assert_allclose(outs[2]["eps"], (10 * a + b) * 0.02**2 / 2, rtol=1e-3)


def test_controller_fmu_refused_in_unsafe_mode_without_unprivileged_uid(plant_fmu_as_controller, monkeypatch):
    """Without the OS sandbox (--unsafe-no-isolation), native code runs only under an unprivileged uid."""
    import labsuite.grading.sandbox as sb

    monkeypatch.setattr(sb, "isolation_status", lambda: sb.Isolation(False, "none", "test: no sandbox"))
    monkeypatch.setattr(sb, "_world_readable_python", lambda: False)
    limits = SandboxLimits(unsafe_no_isolation=True, init_wall_s=4.0)
    with ControllerSession(plant_fmu_as_controller, controls=["eps", "psi"], limits=limits) as s:
        with pytest.raises(ControllerFailure, match="native code") as exc:
            s.init(FMU_INFO)
    assert exc.value.kind == "refused"
