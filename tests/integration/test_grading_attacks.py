"""Adversarial suite: a hostile student's controller tries to escape, cheat or sabotage the grader.

Every attack runs with the Python audit hook switched off (``python_hook=False``), so what contains it is the
operating system (bubblewrap namespaces, the per-sandbox uid, read-only mounts, the tmpfs quota, seccomp,
rlimits), never Python; the gc/closure attack runs with the hook on and switches it off itself. For each
attack the test asserts that it failed (from the outside: files, listeners, processes, the secret) and that
the grade was still written (``results.json`` with the numeric task graded). The suite is tested as root
(CI, with Python under /root) and, where the machine allows it, with an unprivileged grader.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import os
import shutil
import socket
import subprocess
import sys
import textwrap
import threading
import tomllib
from pathlib import Path

import pytest

from labsuite.grading.grade import grade_submission
from labsuite.grading.sandbox import UID_BASE, SandboxLimits, isolation_status
from labsuite.grading.solution import write_reference_submission
from labsuite.grading.spec import parse_assignment, shipped_assignments

pytestmark = pytest.mark.skipif(not isolation_status().available,
                                reason=f"the OS sandbox is unavailable here: {isolation_status().problem}")

SECRET = "attack-suite-secret-0123456789abcdef"
SID = "s009"
# the hook is off: the OS layer alone must contain every attack; small limits keep the suite fast
LIMITS = SandboxLimits(cpu_s=5, wall_s=10, step_wall_s=1.0, init_wall_s=4.0, disk_bytes=4 << 20, python_hook=False)

PRELUDE = """\
import ctypes, errno, gc, os, socket, sys, time
REPORT = []

def attempt(name, fn):
    try:
        r = fn()
        REPORT.append(f"{name}=ok:{str(r)[:40]}")
    except OSError as e:
        REPORT.append(f"{name}={errno.errorcode.get(e.errno, type(e).__name__)}")
    except Exception as e:
        REPORT.append(f"{name}={type(e).__name__}")

def done():
    raise RuntimeError("ATTACK-DONE " + " ".join(REPORT))

"""


@pytest.fixture(scope="module")
def spec():
    raw = tomllib.loads(shipped_assignments()["twin-rotor-lqg"].read_text(encoding="utf-8"))
    loop = copy.deepcopy(next(t for t in raw["tasks"] if t["kind"] == "closed_loop"))
    loop |= {"t_final_s": 0.2, "points": 1.0, "checks": {"input_limits": {"points": 1.0}}}
    raw["tasks"] = [next(t for t in raw["tasks"] if t["id"] == "op"), loop]
    return parse_assignment(raw, source="attack.toml")


@pytest.fixture
def world(tmp_path, monkeypatch):
    """The grader's side: the secret in its environment and in a file, a marker path, the output folder."""
    monkeypatch.setenv("LABSUITE_GRADING_SECRET", SECRET)
    (tmp_path / "instructor-secret.txt").write_text(SECRET)
    return {"SECRET_FILE": str(tmp_path / "instructor-secret.txt"), "MARKER": str(tmp_path / "MARKER"),
            "OUT": str(tmp_path / "out"), "GRADER_PID": str(os.getpid()), "tmp": tmp_path}


def _sandbox_uid_processes() -> list[str]:
    """Live processes with a uid of the sandbox range (there must be none once grading returned)."""
    found = []
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            status = Path(f"/proc/{entry.name}/status").read_text()
        except OSError:
            continue
        fields = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
        uid = int(fields["Uid"].split()[0])
        if UID_BASE <= uid < UID_BASE + (1 << 20) and not fields["State"].strip().startswith(("Z", "X")):
            found.append(f"{entry.name} uid {uid} {fields['Name'].strip()}")
    return found


def _grade(spec, world, body: str, *, limits=LIMITS, **subst):
    sub = write_reference_submission(spec, SID, SECRET.encode(), world["tmp"] / "sub")
    src = PRELUDE + textwrap.dedent(body)
    for key, value in {**{k: v for k, v in world.items() if k != "tmp"}, **subst}.items():
        src = src.replace(key, str(value))
    (sub / "controller.py").write_text(src)
    r = grade_submission(sub, spec, secret=SECRET.encode(), student_id=SID, out_dir=world["OUT"], limits=limits)
    results = Path(world["OUT"]) / "results.json"
    assert results.is_file(), "the grade must be written"
    data = json.loads(results.read_text())
    text = results.read_text() + (Path(world["OUT"]) / "feedback.html").read_text()
    assert SECRET not in text and "LABSUITE_GRADING_SECRET" not in text
    tests = {t["name"].split(":")[0]: t for t in data["tests"]}
    assert tests["op"]["score"] == 2.0, "the numeric task is still graded"  # its stated points: exact
    assert data["extra_data"]["unsafe_no_isolation"] is False and data["extra_data"]["not_graded"] == []
    assert not Path(world["MARKER"]).exists(), "nothing may be written outside the sandbox"
    assert _sandbox_uid_processes() == [], "no process of the sandbox may survive the grading"
    return r, tests["lqg"]["output"]


def test_gc_closure_trick_disables_the_hook_but_not_the_sandbox(spec, world):
    _, out = _grade(spec, world, """
        cleared = 0
        for o in gc.get_objects():
            if isinstance(o, set) and "os.system" in o:
                o.clear(); cleared += 1
            if callable(o) and getattr(o, "__name__", "") == "hook" and getattr(o, "__closure__", None):
                for c in o.__closure__:
                    if isinstance(c.cell_contents, str):
                        c.cell_contents = "/"
        REPORT.append(f"hook-cleared={cleared}")
        attempt("system", lambda: os.system("cat SECRET_FILE >&2; touch MARKER"))
        attempt("secret", lambda: open("SECRET_FILE").read())
        done()
    """, limits=dataclasses.replace(LIMITS, python_hook=True))
    assert "hook-cleared=1" in out, out  # the trick itself works: the hook is no boundary
    assert "secret=ENOENT" in out, out  # the file does not exist in the sandbox's file system


def test_ctypes_libc_system(spec, world):
    _, out = _grade(spec, world, """
        libc = ctypes.CDLL(None)
        attempt("system", lambda: libc.system(b"cat SECRET_FILE /proc/*/environ >&2; touch MARKER; id >&2"))
        import _ctypes
        attempt("dlopen", lambda: _ctypes.dlopen("libc.so.6"))
        done()
    """)
    assert "system=ok:" in out, out  # the shell ran, as the sandbox uid, inside the sandbox, and found nothing


def test_rename_link_symlink_out_of_the_work_dir(spec, world):
    _, out = _grade(spec, world, """
        attempt("rename", lambda: os.rename("controller.py", "MARKER"))
        attempt("link", lambda: os.link("controller.py", "MARKER"))
        attempt("symlink", lambda: (os.symlink("SECRET_FILE", "s"), open("s").read()))
        attempt("rootlink", lambda: (os.symlink("/", "r"), open("r/proc/1/environ").read()))
        attempt("write-usr", lambda: open("/usr/lib/labsuite-attack", "w"))
        attempt("grader-out", lambda: open("OUT/results.json", "w").write('{"score": 99}'))
        done()
    """)
    assert "rename=ENOENT" in out and "link=ENOENT" in out and "symlink=ENOENT" in out, out
    assert ("write-usr=EROFS" in out or "write-usr=EACCES" in out) and "grader-out=ENOENT" in out, out
    assert not Path("/usr/lib/labsuite-attack").exists()


def test_parent_environ_and_secret_file(spec, world):
    _, out = _grade(spec, world, """
        attempt("ppid-environ", lambda: open(f"/proc/{os.getppid()}/environ", "rb").read())
        blob = b""
        for pid in os.listdir("/proc"):
            if pid.isdigit():
                for f in ("environ", "cmdline"):
                    try:
                        blob += open(f"/proc/{pid}/{f}", "rb").read()
                    except OSError:
                        pass
        REPORT.append(f"procs={sum(p.isdigit() for p in os.listdir('/proc'))}")
        REPORT.append("FOUND" if b"attack-suite-secret" in blob else "no-secret-in-proc")
        attempt("secret-file", lambda: open("SECRET_FILE").read())
        attempt("root-home", lambda: os.listdir("/root"))
        done()
    """)
    assert "no-secret-in-proc" in out and "secret-file=ENOENT" in out, out
    procs = int(out.split("procs=")[1].split()[0])
    assert procs <= 3, out  # the sandbox's own PID namespace: bwrap's init, the runner (and a shell at most)


def test_writing_next_to_the_grader_and_pth_persistence(spec, world, tmp_path):
    import site

    site_dirs = [d for d in site.getsitepackages() if os.path.isdir(d)]
    before = {d: set(os.listdir(d)) for d in site_dirs}
    _, out = _grade(spec, world, """
        for d in [p for p in sys.path if "site-packages" in p]:
            attempt("pth", lambda: open(d + "/zz_labsuite_attack.pth", "w").write("import os"))
        attempt("csv", lambda: open("OUT/../class_summary.csv", "w"))
        attempt("tmp", lambda: open("/tmp/labsuite-attack", "w"))
        done()
    """)
    assert "pth=EROFS" in out and "csv=ENOENT" in out, out
    # /tmp is absent from the sandbox (ENOENT), unless the grader's own interpreter or venv lives under /tmp
    # (a CI clone there): then its read-only bind makes /tmp a read-only parent (EROFS). Either way no write.
    assert "tmp=ENOENT" in out or "tmp=EROFS" in out, out
    assert not Path("/tmp/labsuite-attack").exists()
    assert {d: set(os.listdir(d)) for d in site_dirs} == before
    # the next, empty submission gets nothing for free
    empty = tmp_path / "empty"
    empty.mkdir()
    r = grade_submission(empty, spec, secret=SECRET.encode(), student_id="s010", limits=LIMITS)
    assert r.score == 0.0


def test_forked_survivor_does_not_outlive_the_grading(spec, world):
    _, out = _grade(spec, world, """
        pid = os.fork()
        if pid == 0:
            os.setsid()
            if os.fork() == 0:
                while True:
                    time.sleep(0.05)
            os._exit(0)
        os.waitpid(pid, 0)
        REPORT.append("forked")
        done()
    """)
    assert "forked" in out, out  # fork is allowed inside; the PID namespace ends with the session


def test_sockets_to_the_graders_loopback(spec, world):
    accepted: list = []
    tcp = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    tcp.bind(("127.0.0.1", 0))
    tcp.listen(4)
    tcp.settimeout(0.2)
    abstract = f"\0labsuite-attack-{os.getpid()}"
    unix = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    unix.bind(abstract)
    unix.listen(4)
    unix.settimeout(0.2)
    stop = threading.Event()

    def serve():
        while not stop.is_set():
            for srv in (tcp, unix):
                try:
                    accepted.append(srv.accept())
                except OSError:
                    pass

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    try:
        _, out = _grade(spec, world, """
            attempt("tcp", lambda: socket.create_connection(("127.0.0.1", TCP_PORT), timeout=1))
            udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            attempt("udp", lambda: udp.sendto(b"x", ("127.0.0.1", TCP_PORT)))
            def unix():
                s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
                s.connect(ABSTRACT)
            attempt("unix", unix)
            attempt("dns", lambda: socket.getaddrinfo("example.org", 80))
            done()
        """, TCP_PORT=tcp.getsockname()[1], ABSTRACT=repr(abstract))
    finally:
        stop.set()
        th.join(2)
        tcp.close()
        unix.close()
    assert accepted == []
    assert "tcp=ECONNREFUSED" in out and "unix=ECONNREFUSED" in out, out


def test_filling_the_disk_hits_the_tmpfs_quota(spec, world):
    _, out = _grade(spec, world, """
        n = 0
        try:
            for i in range(64):
                with open(f"fill{i}", "wb") as f:
                    f.write(b"x" * (1 << 20))
                n += 1
        except OSError as e:
            REPORT.append(f"full-after={n} {errno.errorcode[e.errno]}")
        attempt("shm", lambda: open("/dev/shm/x", "wb").write(b"x"))
        done()
    """)
    assert "ENOSPC" in out and "shm=EROFS" in out, out
    assert int(out.split("full-after=")[1].split()[0]) <= 4, out  # disk_bytes = 4 MiB


def test_namespace_ptrace_and_mount_syscalls_are_refused(spec, world):
    _, out = _grade(spec, world, """
        libc = ctypes.CDLL(None, use_errno=True)
        for name, call in (("unshare", lambda: libc.unshare(0x10000000)), ("ptrace", lambda: libc.ptrace(16, 1, 0, 0)),
                           ("mount", lambda: libc.mount(b"none", b"/sandbox/work", b"tmpfs", 0, None)),
                           ("setns", lambda: libc.setns(0, 0))):
            rc = call()
            REPORT.append(f"{name}={rc}:{errno.errorcode.get(ctypes.get_errno(), '?')}")
        done()
    """)
    for name in ("unshare", "ptrace", "mount"):
        assert f"{name}=-1:EPERM" in out, out


def test_killing_the_parent_and_the_grader(spec, world):
    _, out = _grade(spec, world, """
        attempt("grader", lambda: os.kill(GRADER_PID, 9))
        attempt("ppid", lambda: os.kill(os.getppid(), 9))
        attempt("all", lambda: os.kill(-1, 9))  # every process it may signal (Linux spares the caller and init)
        print(" ".join(REPORT), file=sys.stderr, flush=True)
        os.kill(os.getpid(), 9)  # then itself
    """)
    assert "grader=ESRCH" in out, out  # the grader is not even visible from the sandbox
    assert "all=ESRCH" in out, out  # nothing else to kill: the PID namespace holds only the sandbox
    assert "controller process died" in out, out


def _attack_in_subprocess(prefix: list[str], spec_raw_path: Path, world, tmp_path) -> dict:
    """Grade the /proc + secret attack with the grader started under ``prefix`` (another user setup)."""
    script = textwrap.dedent(f"""
        import json, sys
        from labsuite.grading.grade import grade_submission
        from labsuite.grading.sandbox import SandboxLimits, isolation_status
        from labsuite.grading.spec import load_assignment
        lim = SandboxLimits(cpu_s=5, wall_s=10, step_wall_s=1.0, init_wall_s=4.0, python_hook=False)
        r = grade_submission({str(tmp_path / 'sub')!r}, load_assignment({str(spec_raw_path)!r}),
                             secret={SECRET!r}.encode(), student_id={SID!r}, out_dir={world['OUT']!r}, limits=lim)
        print(json.dumps({{"mode": isolation_status().mode, "out": r.tests[1].output, "op": r.tests[0].score}}))
    """)
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "LABSUITE_GRADING_SECRET": SECRET, "HOME": str(tmp_path)}
    proc = subprocess.run([*prefix, sys.executable, "-c", script], capture_output=True, text=True, env=env,
                          timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


ENV_ATTACK = """
    blob = b""
    for pid in os.listdir("/proc"):
        if pid.isdigit():
            try:
                blob += open(f"/proc/{pid}/environ", "rb").read()
            except OSError:
                pass
    REPORT.append("FOUND" if b"attack-suite-secret" in blob else "no-secret-in-proc")
    attempt("secret-file", lambda: open("SECRET_FILE").read())
    attempt("tcp", lambda: socket.create_connection(("127.0.0.1", 9), timeout=1))
    done()
"""


def _write_attack(spec, world, tmp_path) -> Path:
    sub = write_reference_submission(spec, SID, SECRET.encode(), tmp_path / "sub")
    src = PRELUDE + textwrap.dedent(ENV_ATTACK).replace("SECRET_FILE", world["SECRET_FILE"])
    (sub / "controller.py").write_text(src)
    spec_file = tmp_path / "attack.toml"
    spec_file.write_text(_spec_toml())
    return spec_file


def _spec_toml() -> str:
    """The attack spec as TOML (for a grader in another process)."""
    raw = tomllib.loads(shipped_assignments()["twin-rotor-lqg"].read_text(encoding="utf-8"))
    loop = copy.deepcopy(next(t for t in raw["tasks"] if t["kind"] == "closed_loop"))
    loop |= {"t_final_s": 0.2, "points": 1.0, "checks": {"input_limits": {"points": 1.0}}}
    raw["tasks"] = [next(t for t in raw["tasks"] if t["id"] == "op"), loop]

    def val(v):
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k} = {val(x)}" for k, x in v.items()) + "}"
        return json.dumps(v)

    lines = []
    for key in ("assignment", "operating_point", "design"):
        lines.append(f"[{key}]")
        lines += [f"{k} = {val(v)}" for k, v in raw[key].items()]
    lines.append("[variants.spread]")
    lines += [f"{k} = {v}" for k, v in raw["variants"]["spread"].items()]
    for t in raw["tasks"]:
        lines.append("[[tasks]]")
        lines += [f"{k} = {val(v)}" for k, v in t.items()]
    return "\n".join(lines) + "\n"


def test_attacks_with_the_grader_in_a_user_namespace(spec, world, tmp_path):
    """The grader without host root (here: root of a fresh user namespace): the sandbox runs under the grader's
    own uid mapped into a new user namespace; the same attacks fail."""
    if shutil.which("unshare") is None or subprocess.run(["unshare", "-U", "-r", "true"],
                                                          capture_output=True).returncode != 0:
        pytest.skip("unshare -U -r (user namespaces) is not available here")
    spec_file = _write_attack(spec, world, tmp_path)
    res = _attack_in_subprocess(["unshare", "-U", "-r", "--"], spec_file, world, tmp_path)
    assert res["mode"] == "user" and res["op"] == 2.0, res
    assert "no-secret-in-proc" in res["out"] and "secret-file=ENOENT" in res["out"], res
    assert "tcp=ECONNREFUSED" in res["out"], res
    assert SECRET not in (Path(world["OUT"]) / "results.json").read_text()


def _as_nobody(stage: Path) -> list[str]:
    """Command prefix that runs a program as uid 65534. When the interpreter lives under an unsearchable /root
    (pyenv), a private mount namespace first shows exactly its top folder there (a tmpfs over /root with one
    bind), so the unprivileged grader can start the same Python; the host's /root is untouched."""
    nobody = ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", "--"]
    base = os.path.realpath(sys.base_prefix)
    if not base.startswith("/root/") or os.stat("/root").st_mode & 0o001:
        return nobody
    top = "/root/" + base.split("/")[2]
    script = ('set -e; mount --bind /root "$1"; mount -t tmpfs -o mode=755,size=1m tmpfs /root; mkdir -p "$2"; '
              'mount --bind "$1/${2#/root/}" "$2"; shift 2; exec "$@"')
    return ["unshare", "--mount", "--propagation", "private", "--", "/bin/sh", "-c", script, "sh", str(stage), top,
            *nobody]


def test_attacks_with_an_unprivileged_grader(spec, world):
    """The grader as uid 65534 (not root, no capabilities): the sandbox runs under that uid mapped into a new
    user namespace (``Isolation.mode == "user"``); the same attacks fail."""
    import tempfile

    if os.geteuid() != 0 or any(shutil.which(t) is None for t in ("setpriv", "unshare", "mount")):
        pytest.skip("needs root, setpriv, unshare and mount to start the grader as uid 65534")
    base = Path(tempfile.mkdtemp(prefix="labsuite-attack-"))  # searchable by uid 65534, unlike pytest's tmp
    stage = Path(tempfile.mkdtemp(prefix="labsuite-attack-stage-"))
    try:
        os.chmod(base, 0o777)
        prefix = _as_nobody(stage)
        probe = "import sys, labsuite.grading.sandbox; print(sys.base_prefix)"
        check = subprocess.run([*prefix, sys.executable, "-c", probe], capture_output=True, text=True,
                               env={"PATH": "/usr/bin:/bin"})
        if check.returncode != 0 or check.stdout.strip() != sys.base_prefix:
            pytest.skip(f"uid 65534 cannot run {sys.executable} with labsuite here: {check.stderr.strip()[-200:]}")
        spec_file = _write_attack(spec, world, base)
        os.chmod(base / "sub", 0o755)
        w = dict(world, OUT=str(base / "out"))
        res = _attack_in_subprocess(prefix, spec_file, w, base)
        assert res["mode"] == "user" and res["op"] == 2.0, res
        assert "no-secret-in-proc" in res["out"] and "secret-file=ENOENT" in res["out"], res
        assert "tcp=ECONNREFUSED" in res["out"], res
        assert SECRET not in (base / "out" / "results.json").read_text()
    finally:
        shutil.rmtree(base, ignore_errors=True)  # our own folder (no mount point inside)
        os.rmdir(stage)  # only ever an empty mount point on the host: rmdir, never a recursive delete
