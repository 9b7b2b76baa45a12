"""Run a student's controller in a separate, resource-limited process (see ``_runner.py`` for the inside).

Isolation layers (each one alone would be weak; together they contain the adversarial tests):

* a separate process (``python -I _runner.py``) in its own session, killed as a process group;
* resource limits set by the runner before any student code: ``RLIMIT_CPU``, ``RLIMIT_AS``, ``RLIMIT_FSIZE``,
  ``RLIMIT_NPROC``, ``RLIMIT_NOFILE``, no core dumps; plus a wall-time deadline per message and per session
  enforced here (``select`` on the pipe, then ``SIGKILL``);
* a fresh, empty working directory holding only the controller file, and a scrubbed environment (no
  instructor secret, no ``PYTHONPATH``; only ``PATH``, ``HOME``/``TMPDIR`` = the working directory, one BLAS
  thread);
* an unprivileged uid (``nobody``) when the grader runs as root, which also makes ``RLIMIT_NPROC`` effective;
* no network: a new network namespace (``unshare -n``) when available, and in every case the runner's audit
  hook refuses socket creation, process creation and ``ctypes`` library loading.

The student process only receives ``(t_s, y)`` and returns ``u``: the grader steps the plant.
"""

from __future__ import annotations

import json
import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

__all__ = ["SandboxLimits", "ControllerSession", "ControllerFailure", "network_isolation", "isolation_summary"]

NOBODY_UID = 65534
_RUNNER = Path(__file__).with_name("_runner.py")
_MAX_LINE_BYTES = 1 << 16


@dataclass(frozen=True)
class SandboxLimits:
    """Resource limits of one controller process.

    Parameters
    ----------
    cpu_s : float
        CPU-time limit (``RLIMIT_CPU``) in s.
    wall_s : float
        Wall-time budget of the whole session in s.
    step_wall_s : float
        Wall-time limit of one ``step`` reply in s.
    init_wall_s : float
        Wall-time limit of loading and constructing the controller in s.
    memory_bytes : int
        Address-space limit (``RLIMIT_AS``) in bytes.
    file_bytes : int
        Largest file the process may write (``RLIMIT_FSIZE``) in bytes.
    nproc : int
        ``RLIMIT_NPROC`` (processes + threads of the sandbox uid).
    stderr_bytes : int
        How much of the controller's output is kept for the feedback.
    allow_native_same_uid : bool
        Run a ``controller.fmu`` (native code, which the Python audit hook cannot constrain) even when the
        sandbox cannot drop to an unprivileged uid. Off by default: such an FMU could read the grader's files.
    """

    cpu_s: float = 30.0
    wall_s: float = 60.0
    step_wall_s: float = 2.0
    init_wall_s: float = 15.0
    memory_bytes: int = 1 << 30
    file_bytes: int = 8 << 20
    nproc: int = 64
    stderr_bytes: int = 4000
    allow_native_same_uid: bool = False


class ControllerFailure(Exception):
    """The student's controller failed (error, timeout, killed, protocol violation); becomes feedback."""

    def __init__(self, message: str, *, kind: str):
        self.kind = kind
        super().__init__(message)


@lru_cache(maxsize=1)
def network_isolation() -> str:
    """``"namespace"`` when ``unshare -n`` works here, else ``"audit-hook"`` (sockets refused in Python)."""
    exe = shutil.which("unshare")
    if exe is None:
        return "audit-hook"
    try:
        ok = subprocess.run([exe, "-n", "true"], capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.SubprocessError):
        ok = False
    return "namespace" if ok else "audit-hook"


@lru_cache(maxsize=1)
def _world_readable_python() -> bool:
    """Whether an unprivileged uid can run this interpreter (every parent directory world-executable)."""
    import stat

    for top in {sys.base_prefix, sys.prefix, os.path.dirname(os.__file__)}:
        path = Path(top).resolve()
        for part in [path, *path.parents]:
            try:
                if not part.stat().st_mode & stat.S_IXOTH:
                    return False
            except OSError:
                return False
    return True


def _can_drop_uid() -> bool:
    return os.geteuid() == 0 and _world_readable_python()


def isolation_summary() -> str:
    """One line describing the isolation this machine provides (printed in the feedback and the report)."""
    uid = ("uid nobody" if os.geteuid() == 0 and _world_readable_python()
           else "same uid (Python not readable by nobody)" if os.geteuid() == 0 else "same uid (grader not root)")
    return (f"separate process, rlimits CPU/AS/FSIZE/NPROC/NOFILE, wall-time kill, fresh empty directory, scrubbed "
            f"environment, network: {network_isolation()} + audit hook, {uid}")


class ControllerSession:
    """A running controller process; use as a context manager (the process is always killed on exit).

    Parameters
    ----------
    controller_file : Path
        ``controller.py`` or ``controller.fmu`` (copied into a fresh working directory).
    controls : sequence of str
        Names of the control inputs the controller must return.
    limits : SandboxLimits
        Resource limits.
    """

    def __init__(self, controller_file: Path, *, controls, limits: SandboxLimits | None = None):
        self.controller_file = Path(controller_file)
        self.controls = list(controls)
        self.limits = limits or SandboxLimits()
        self.proc: subprocess.Popen | None = None
        self._buf = b""
        self._t_start = 0.0
        self.isolation = network_isolation()

    # -- lifecycle ---------------------------------------------------------------------
    def __enter__(self) -> ControllerSession:
        self.refused = None
        if self.controller_file.suffix == ".fmu" and not _can_drop_uid() and not self.limits.allow_native_same_uid:
            self.refused = ("controller.fmu holds native code, which this grader runs only under an unprivileged uid "
                            "(not available here); submit controller.py, or the instructor can allow it with "
                            "--allow-native-fmu")
            self.proc = None
            self._tmp = tempfile.mkdtemp(prefix="labsuite-grade-")
            self._stderr_path = Path(self._tmp) / "stderr.txt"
            self._stderr = open(self._stderr_path, "wb")  # noqa: SIM115 - closed in __exit__
            return self
        self._tmp = tempfile.mkdtemp(prefix="labsuite-grade-")
        work = Path(self._tmp) / "work"
        work.mkdir()
        shutil.copyfile(self.controller_file, work / self.controller_file.name)
        self._stderr_path = Path(self._tmp) / "stderr.txt"
        root = _can_drop_uid()
        if root:
            os.chown(work, NOBODY_UID, NOBODY_UID)
            os.chown(work / self.controller_file.name, NOBODY_UID, NOBODY_UID)
            os.chmod(self._tmp, 0o711)
        args = {"workdir": str(work), "file": self.controller_file.name,
                "kind": "fmu" if self.controller_file.suffix == ".fmu" else "py", "controls": self.controls,
                "cpu_s": int(self.limits.cpu_s), "memory_bytes": int(self.limits.memory_bytes),
                "file_bytes": int(self.limits.file_bytes), "nproc": int(self.limits.nproc),
                "uid": NOBODY_UID if root else None, "gid": NOBODY_UID if root else None}
        cmd = [sys.executable, "-I", str(_RUNNER), json.dumps(args)]
        if self.isolation == "namespace":
            cmd = [shutil.which("unshare"), "-n", "--", *cmd]
        env = {"PATH": "/usr/bin:/bin", "HOME": str(work), "TMPDIR": str(work), "LANG": "C.UTF-8",
               "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
        self._stderr = open(self._stderr_path, "wb")  # noqa: SIM115 - closed in __exit__
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._stderr,
                                     cwd=str(work), env=env, start_new_session=True, close_fds=True)
        self._t_start = time.monotonic()
        return self

    def __exit__(self, *exc) -> None:
        self.kill()
        self._stderr.close()
        shutil.rmtree(self._tmp, ignore_errors=True)

    def kill(self) -> None:
        """Kill the controller's whole process group (idempotent)."""
        if self.proc is None:
            return
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                self.proc.kill()
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:  # pragma: no cover
            pass
        for pipe in (self.proc.stdin, self.proc.stdout):
            if pipe:
                pipe.close()

    def stderr_tail(self) -> str:
        """The last :attr:`SandboxLimits.stderr_bytes` of the controller's output."""
        try:
            self._stderr.flush()
            data = self._stderr_path.read_bytes()
        except OSError:
            return ""
        return data[-self.limits.stderr_bytes:].decode("utf-8", "replace")

    # -- protocol ----------------------------------------------------------------------
    def _request(self, obj, *, timeout_s: float) -> dict:
        if self.refused:
            raise ControllerFailure(self.refused, kind="refused")
        assert self.proc is not None
        left = self.limits.wall_s - (time.monotonic() - self._t_start)
        if left <= 0:
            self.kill()
            raise ControllerFailure(f"wall-time budget of {self.limits.wall_s:g} s exhausted", kind="timeout")
        try:
            self.proc.stdin.write((json.dumps(obj) + "\n").encode())
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError):
            raise self._died() from None
        deadline = time.monotonic() + min(timeout_s, left)
        fd = self.proc.stdout.fileno()
        while b"\n" not in self._buf:
            wait = deadline - time.monotonic()
            if wait <= 0:
                self.kill()
                raise ControllerFailure(f"no reply within {min(timeout_s, left):.3g} s (infinite loop or too slow); "
                                        "the process was killed", kind="timeout")
            ready, _, _ = select.select([fd], [], [], wait)
            if not ready:
                continue
            chunk = os.read(fd, 65536)
            if not chunk:
                raise self._died()
            self._buf += chunk
            if len(self._buf) > _MAX_LINE_BYTES:
                self.kill()
                raise ControllerFailure("protocol violation: reply too long", kind="protocol")
        line, _, self._buf = self._buf.partition(b"\n")
        try:
            reply = json.loads(line)
        except ValueError:
            self.kill()
            raise ControllerFailure("protocol violation: the runner's reply is not JSON", kind="protocol") from None
        if "error" in reply:
            tb = reply.get("traceback", "")
            raise ControllerFailure(f"{reply['error']} (while {reply.get('where', '?')})" + (f"\n{tb}" if tb else ""),
                                    kind="error")
        return reply

    def _died(self) -> ControllerFailure:
        assert self.proc is not None
        try:
            rc = self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:  # pragma: no cover
            self.kill()
            rc = self.proc.returncode
        reason = {-signal.SIGKILL: "killed (SIGKILL: memory or CPU limit)", -signal.SIGXCPU: "CPU-time limit exceeded",
                  -signal.SIGXFSZ: "file-size limit exceeded", -signal.SIGSEGV: "segmentation fault"}
        why = reason.get(rc, f"exit status {rc}")
        tail = self.stderr_tail().strip().splitlines()[-3:]
        return ControllerFailure(f"controller process died: {why}" + (f"; last output: {' | '.join(tail)}"
                                                                       if tail else ""), kind="crash")

    def init(self, info: dict) -> None:
        """Load (first call) or re-create (later calls) the controller with ``info``."""
        self._request({"cmd": "init", "info": info}, timeout_s=self.limits.init_wall_s)

    def step(self, t_s: float, y: dict[str, float]) -> dict[str, float]:
        """Send one sample of measurements; return the controls (validated finite by the runner)."""
        return self._request({"cmd": "step", "t_s": t_s, "y": y}, timeout_s=self.limits.step_wall_s)["u"]
