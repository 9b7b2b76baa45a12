"""Run a student's controller in an operating-system sandbox (bubblewrap); see ``_runner.py`` for the inside.

The security boundary is the kernel's, never Python's (docs/grading.md, "The sandbox"). Each controller
session is one ``bwrap`` sandbox:

* new user, PID, mount, IPC, UTS, network and (where available) cgroup namespaces (``--unshare-all``); the
  network namespace has only its own loopback; ``--die-with-parent`` and ``--new-session``; every capability
  dropped; further user namespaces disabled (``--disable-userns``) and a seccomp filter
  (:mod:`labsuite.grading.seccomp`) denying ``ptrace``, namespace, mount, ``bpf``, keyring and similar syscalls;
* a distinct unprivileged uid/gid per sandbox when the grader is root (``2_100_000_000 + k``, reserved with a
  lock file for as long as the session lives): the grader drops to that uid (``setpriv``) before starting
  ``bwrap``, so the student's processes are that uid outside the sandbox too, own no file of the host,
  count their own ``RLIMIT_NPROC`` and cannot signal another sandbox; when the grader is not root the
  sandbox runs under the grader's uid mapped to that uid inside a fresh user namespace;
* a root file system holding only read-only binds of ``/usr`` (and the ``/lib*``, ``/bin`` links), the
  interpreter's prefix and the grader's site-packages (numpy, scipy, fmpy), ``/etc/ld.so.cache``, the
  labsuite package only when the assignment allows it; a private, size-limited tmpfs ``/sandbox/work`` holding a
  copy of the controller; ``/proc`` of the new PID namespace and a minimal read-only ``/dev``. An interpreter
  in a directory the sandbox uid cannot traverse (pyenv under ``/root``) is first bind-mounted on a
  traversable staging directory inside a private mount namespace of the grader (``unshare --mount``), so
  exactly the interpreter's prefix is visible, never the rest of ``/root``;
* an empty environment (``--clearenv`` + ``PATH``, ``HOME``/``TMPDIR`` = ``/sandbox/work``, one BLAS thread);
  ``bwrap`` itself is started with the same minimal environment, so no process in the sandbox can read the
  grader's environment;
* resource limits set by the runner before any student code (CPU, address space, file size, processes, open
  files, no core dumps) and a wall-time deadline per reply and per session enforced here with ``select``;
  the session ends with ``SIGKILL`` of ``bwrap``, which takes the whole PID namespace with it, and (as root)
  with a sweep that kills any process left with the sandbox uid.

If the sandbox cannot be set up (no ``bwrap``, user namespaces disabled), :func:`isolation_status` says why
and what to install or enable, and sessions refuse to run (fail closed) unless the instructor passes
``SandboxLimits(unsafe_no_isolation=True)`` (``--unsafe-no-isolation``): then the runner is started as a
plain process (rlimits, ``unshare -n`` when available, uid ``nobody`` when possible, the Python audit hook),
which is only fit for trusted code, and the feedback and ``results.json`` say so.

The student process only receives ``(t_s, y)`` and returns ``u`` over pipes: the grader steps the plant.
"""

from __future__ import annotations

import errno
import fcntl
import hashlib
import itertools
import json
import math
import os
import select
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

__all__ = ["SandboxLimits", "ControllerSession", "ControllerFailure", "Isolation", "isolation_status",
           "isolation_summary", "network_isolation", "sandbox_processes", "UID_BASE"]

NOBODY_UID = 65534
#: First uid of the per-sandbox range (far above any login uid, /etc/subuid range or nobody).
UID_BASE = 2_100_000_000
_UID_SPAN = 1 << 20
_RUNNER = Path(__file__).with_name("_runner.py")
_MAX_LINE_BYTES = 1 << 16
#: The sandbox's private tmpfs work directory and the runner's path (outside any host path that is bound).
WORKDIR = "/sandbox/work"
_RUNNER_IN = "/sandbox/runner.py"
_SANDBOX_ENV = {"PATH": "/usr/bin:/bin", "HOME": WORKDIR, "TMPDIR": WORKDIR, "LANG": "C.UTF-8",
                "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
_LAUNCH_ENV = {"PATH": "/usr/sbin:/usr/bin:/sbin:/bin", "LANG": "C.UTF-8"}
# mount the staged sources, then exec the rest (setpriv ... bwrap ...): runs as root in a private mount namespace
_STAGE_SH = 'set -e; while [ "$1" != "--" ]; do mount --bind "$1" "$2"; shift 2; done; shift; exec "$@"'


@dataclass(frozen=True)
class SandboxLimits:
    """Resource limits and isolation options of one controller session.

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
        Address-space limit (``RLIMIT_AS``) per process in bytes.
    file_bytes : int
        Largest file the process may write (``RLIMIT_FSIZE``) in bytes.
    disk_bytes : int
        Size of the sandbox's private tmpfs work directory in bytes (the disk quota).
    nproc : int
        ``RLIMIT_NPROC`` (processes + threads of the sandbox uid).
    nofile : int
        ``RLIMIT_NOFILE`` (open files).
    stderr_bytes : int
        How much of the controller's output is kept for the feedback.
    expose_labsuite : bool
        Make the labsuite package importable in the sandbox (the assignment's ``labsuite_in_sandbox``).
    python_hook : bool
        Install the runner's Python audit hook as a second layer with readable messages (nothing depends on
        it; the attack tests switch it off to show that the OS layer alone contains them).
    unsafe_no_isolation : bool
        Run without the OS sandbox when it cannot be set up (trusted local use only; recorded in the results).
    allow_native_same_uid : bool
        Only with ``unsafe_no_isolation``: run a ``controller.fmu`` (native code) even when the process cannot
        drop to an unprivileged uid.
    """

    cpu_s: float = 30.0
    wall_s: float = 60.0
    step_wall_s: float = 2.0
    init_wall_s: float = 15.0
    memory_bytes: int = 1 << 30
    file_bytes: int = 8 << 20
    disk_bytes: int = 64 << 20
    nproc: int = 32
    nofile: int = 64
    stderr_bytes: int = 4000
    expose_labsuite: bool = False
    python_hook: bool = True
    unsafe_no_isolation: bool = False
    allow_native_same_uid: bool = False


class ControllerFailure(Exception):
    """The student's controller failed (error, timeout, killed, protocol violation); becomes feedback.

    ``kind`` is ``"error"``, ``"timeout"``, ``"crash"``, ``"protocol"``, ``"refused"`` or ``"isolation"``
    (the sandbox cannot be set up on this machine: the task is not graded).
    """

    def __init__(self, message: str, *, kind: str):
        self.kind = kind
        super().__init__(message)


@dataclass(frozen=True)
class Isolation:
    """What this machine's sandbox provides (see :func:`isolation_status`).

    Parameters
    ----------
    available : bool
        Whether the bubblewrap sandbox works here.
    mode : str
        ``"root"`` (grader is root: a distinct uid per sandbox), ``"user"`` (grader's uid in a user
        namespace) or ``"none"``.
    problem : str or None
        Why the sandbox is not available and what to install or enable (for the instructor).
    seccomp : bool
        Whether the seccomp filter is applied (x86_64 and aarch64).
    bwrap_version : str
        ``bwrap --version`` output.
    """

    available: bool
    mode: str
    problem: str | None = None
    seccomp: bool = False
    bwrap_version: str = ""

    def summary(self, *, unsafe: bool = False) -> str:
        """One line for the feedback page and results.json."""
        if not self.available:
            return ("UNSAFE: no operating-system isolation (--unsafe-no-isolation; trusted code only): separate "
                    "process, rlimits, audit hook" if unsafe else f"sandbox unavailable: {self.problem}")
        uid = ("a distinct unprivileged uid per submission" if self.mode == "root"
               else "the grader's uid in a user namespace")
        return (f"bubblewrap ({self.bwrap_version}): new user/pid/mount/ipc/uts/net namespaces, {uid}, read-only "
                f"interpreter and libraries, private size-limited tmpfs work dir, no network, all capabilities "
                f"dropped, {'seccomp filter, ' if self.seccomp else 'no seccomp filter (architecture), '}"
                "rlimits CPU/AS/FSIZE/NPROC/NOFILE, wall-time kill")


_INSTALL_HINT = ("install bubblewrap (Debian/Ubuntu: apt-get install bubblewrap) and allow user namespaces "
                 "(sysctl user.max_user_namespaces > 0; Debian < 11: kernel.unprivileged_userns_clone=1; Ubuntu "
                 ">= 23.10: kernel.apparmor_restrict_unprivileged_userns=0 or an AppArmor profile for bwrap; in a "
                 "container: a seccomp profile that allows unshare/clone with CLONE_NEWUSER). Until then "
                 "closed-loop tasks are not graded; for trusted code only, pass --unsafe-no-isolation")


def _in_initial_userns() -> bool:
    try:
        fields = Path("/proc/self/uid_map").read_text().split()
    except OSError:
        return False
    return fields[:3] == ["0", "0", "4294967295"]


def _root_mode() -> bool:
    """Whether the grader can give each sandbox its own host uid (root in the initial user namespace)."""
    return os.geteuid() == 0 and _in_initial_userns()


@lru_cache(maxsize=1)
def isolation_status() -> Isolation:
    """Probe once per process whether the sandbox works here (starts one trivial sandbox, ~20 ms)."""
    from labsuite.grading.seccomp import sandbox_filter

    bwrap = shutil.which("bwrap")
    if bwrap is None:
        return Isolation(False, "none", f"bubblewrap ('bwrap') is not installed: {_INSTALL_HINT}")
    root = _root_mode()
    if root:
        missing = [t for t in ("unshare", "setpriv", "mount") if shutil.which(t, path=_LAUNCH_ENV["PATH"]) is None]
        if missing:
            return Isolation(False, "none", f"{', '.join(missing)} not found (Debian/Ubuntu: apt-get install "
                                            "util-linux mount); they start the sandbox under its own uid")
    try:
        version = subprocess.run([bwrap, "--version"], capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError) as exc:
        return Isolation(False, "none", f"bwrap cannot be run ({exc}): {_INSTALL_HINT}")
    iso = Isolation(True, "root" if root else "user", None, sandbox_filter() is not None, version)
    try:
        with _Launch(iso, SandboxLimits(), files={}, argv=["-I", "-S", "-c", "pass"], uid_hint="probe") as launch:
            proc = subprocess.run(launch.cmd, env=launch.env, pass_fds=launch.fds, capture_output=True, text=True,
                                  timeout=30, stdin=subprocess.DEVNULL)
    except (OSError, subprocess.SubprocessError) as exc:
        return Isolation(False, "none", f"the sandbox cannot be started ({exc}): {_INSTALL_HINT}")
    if proc.returncode != 0:
        why = " | ".join((proc.stderr or proc.stdout).strip().splitlines()[-2:]) or f"exit {proc.returncode}"
        return Isolation(False, "none", f"a test sandbox failed ({why}): {_INSTALL_HINT}")
    return iso


def isolation_summary(*, unsafe: bool = False) -> str:
    """One line describing the isolation used on this machine (printed in the feedback and results.json)."""
    return isolation_status().summary(unsafe=unsafe)


def network_isolation() -> str:
    """``"namespace"`` when controllers run without network access (the sandbox's own namespace, or
    ``unshare -n`` in unsafe mode), else ``"audit-hook"``."""
    if isolation_status().available or _unshare_net_works():
        return "namespace"
    return "audit-hook"


@lru_cache(maxsize=1)
def _unshare_net_works() -> bool:
    exe = shutil.which("unshare")
    if exe is None:
        return False
    try:
        return subprocess.run([exe, "-n", "true"], capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


# -- the sandbox's file system ----------------------------------------------------------------------------
def _traversable(path: str) -> bool:
    """Whether every directory from / to ``path`` can be searched by any uid (o+x)."""
    p = Path(path)
    for part in [p, *p.parents]:
        try:
            if not part.stat().st_mode & stat.S_IXOTH:
                return False
        except OSError:
            return False
    return True


def _inside(path: str, root: str) -> bool:
    return path == root or path.startswith(root.rstrip("/") + "/")


@lru_cache(maxsize=2)
def _python_view(expose_labsuite: bool) -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
    """``(binds, sys_path, masks)``: host directories bound read-only at the same path, the runner's
    ``sys.path`` additions, and directories hidden under an empty read-only tmpfs (labsuite when not exposed)."""
    import site
    import sysconfig

    import labsuite

    real = os.path.realpath
    base = real(sys.base_prefix)
    binds = [] if _inside(base, "/usr") else [base]
    exe_dir = os.path.dirname(real(sys.executable))
    if not any(_inside(exe_dir, b) for b in ["/usr", *binds]):
        binds.append(exe_dir)
    paths: list[str] = []
    for p in [sysconfig.get_paths()[k] for k in ("purelib", "platlib")] + list(site.getsitepackages()):
        p = real(p)
        if os.path.isdir(p) and p not in paths:
            paths.append(p)
    for p in paths:
        if not any(_inside(p, b) for b in ["/usr", *binds]):
            binds.append(p)
    pkg = real(os.path.dirname(labsuite.__file__))
    masks: list[str] = []
    if expose_labsuite:
        if not any(_inside(pkg, p) for p in paths):
            binds.append(pkg)
            paths.append(os.path.dirname(pkg))
    else:
        masks = [pkg] if any(_inside(pkg, b) for b in ["/usr", *binds]) else []
    return tuple(binds), tuple(paths), tuple(masks)


def _system_binds() -> list[str]:
    """bwrap arguments for /usr and the top-level links or directories of a (merged-/usr or not) system."""
    args = ["--ro-bind", "/usr", "/usr"]
    for top in ("/bin", "/sbin", "/lib", "/lib32", "/lib64", "/libx32"):
        if os.path.islink(top):
            args += ["--symlink", os.readlink(top), top]
        elif os.path.isdir(top):
            args += ["--ro-bind", top, top]
    for f in ("/etc/ld.so.cache", "/etc/ld.so.conf", "/etc/localtime"):
        if os.path.exists(f):
            args += ["--ro-bind", f, f]
    return args


# -- uids -------------------------------------------------------------------------------------------------
_uid_counter = itertools.count()


def _lock_dir() -> Path:
    d = Path(tempfile.gettempdir()) / f"labsuite-sandbox-uids-{os.geteuid()}"
    try:
        d.mkdir(mode=0o700)
    except FileExistsError:
        pass
    st = d.lstat()
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.geteuid() or st.st_mode & 0o077:
        raise OSError(errno.EPERM, f"{d} is not a private directory of this user")
    return d


def _reserve_uid(hint: str) -> tuple[int, int]:
    """A uid of the sandbox range no other live session holds: ``(uid, lock fd)`` (the lock lives with the fd)."""
    d = _lock_dir()
    start = int.from_bytes(hashlib.sha256(f"{hint}/{os.getpid()}/{next(_uid_counter)}/{time.time_ns()}".encode())
                           .digest()[:8], "little") % _UID_SPAN
    for k in range(256):
        uid = UID_BASE + (start + k) % _UID_SPAN
        path = d / f"{uid}.lock"
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            # the holder unlinks the file when it releases the uid: a lock on an unlinked file is no lock
            if os.fstat(fd).st_ino != os.stat(path, follow_symlinks=False).st_ino:
                raise BlockingIOError
        except (BlockingIOError, FileNotFoundError):
            os.close(fd)
            continue
        if not sandbox_processes(uid):
            return uid, fd
        _release_uid(uid, fd)
    raise OSError(errno.EAGAIN, "no free sandbox uid")


def _release_uid(uid: int, fd: int) -> None:
    """Give a reserved uid back (unlink its lock file while still holding the lock, then close)."""
    try:
        os.unlink(_lock_dir() / f"{uid}.lock")
    except OSError:
        pass
    os.close(fd)


def sandbox_processes(uid: int) -> list[int]:
    """Pids of the live (not zombie) processes whose real uid is ``uid`` (proof that a sandbox left nothing
    running behind it)."""
    pids = []
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            with open(f"/proc/{entry.name}/status", "rb") as fh:
                status = dict(line.split(b":", 1) for line in fh.read().splitlines() if b":" in line)
            if int(status[b"Uid"].split()[0]) == uid and not status[b"State"].strip().startswith((b"Z", b"X")):
                pids.append(int(entry.name))
        except (OSError, ValueError, IndexError, KeyError):
            continue
    return pids


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except (OSError, ValueError):
        return []


class _Launch:
    """The command line of one sandbox, its inherited fds (memfds with the runner, the controller, the
    seccomp program), the staging directory and the reserved uid; a context manager that releases them."""

    def __init__(self, iso: Isolation, limits: SandboxLimits, *, files: dict[str, bytes], argv: list[str],
                 uid_hint: str):
        self.iso, self.limits, self.files, self.argv, self.uid_hint = iso, limits, files, argv, uid_hint
        self.fds: list[int] = []
        self.stage: str | None = None
        self.uid = None
        self._uid_fd = None
        self.env = dict(_LAUNCH_ENV)

    def _memfd(self, name: str, data: bytes) -> int:
        fd = os.memfd_create(name, 0)  # inheritable only through pass_fds
        _write_all(fd, data)
        os.lseek(fd, 0, os.SEEK_SET)
        self.fds.append(fd)
        return fd

    def __enter__(self) -> _Launch:
        from labsuite.grading.seccomp import sandbox_filter

        try:
            self._build(sandbox_filter)
        except BaseException:
            self.__exit__()
            raise
        return self

    def _build(self, sandbox_filter) -> None:
        lim = self.limits
        root = self.iso.mode == "root"
        self.uid, self._uid_fd = _reserve_uid(self.uid_hint)
        binds, _, masks = _python_view(lim.expose_labsuite)
        if any(_inside(b, "/sandbox") for b in binds):  # pragma: no cover - a Python installed under /sandbox
            raise OSError(errno.EEXIST, "the interpreter lives under /sandbox, the sandbox's own directory")
        stage_pairs: list[str] = []
        bw = ["bwrap", "--unshare-all", "--unshare-user", "--disable-userns", "--die-with-parent", "--new-session",
              "--cap-drop", "ALL", "--hostname", "sandbox", "--uid", str(self.uid), "--gid", str(self.uid)]
        bw += _system_binds()
        if root:
            self.stage = tempfile.mkdtemp(prefix="labsuite-stage-")
            os.chmod(self.stage, 0o711)
        for i, src in enumerate(binds):
            if root and not _traversable(src):
                mnt = os.path.join(self.stage, str(i))
                os.mkdir(mnt)
                os.chmod(mnt, 0o755)
                stage_pairs += [src, mnt]
                bw += ["--ro-bind", mnt, src]
            else:
                bw += ["--ro-bind", src, src]
        for m in masks:
            bw += ["--size", "4096", "--tmpfs", m, "--remount-ro", m]
        bw += ["--proc", "/proc", "--dev", "/dev", "--remount-ro", "/dev",
               "--size", str(int(lim.disk_bytes)), "--perms", "0700", "--tmpfs", WORKDIR]
        bw += ["--perms", "0444", "--file", str(self._memfd("runner", _RUNNER.read_bytes())), _RUNNER_IN]
        for name, data in self.files.items():
            bw += ["--perms", "0644", "--file", str(self._memfd(name, data)), f"{WORKDIR}/{name}"]
        prog = sandbox_filter()
        if prog is not None:
            bw += ["--seccomp", str(self._memfd("seccomp", prog))]
        bw += ["--remount-ro", "/", "--clearenv"]
        for k, v in _SANDBOX_ENV.items():
            bw += ["--setenv", k, v]
        bw += ["--chdir", WORKDIR, "--", os.path.realpath(sys.executable), *self.argv]
        if root:
            bw = ["setpriv", f"--reuid={self.uid}", f"--regid={self.uid}", "--clear-groups", "--inh-caps=-all",
                  "--bounding-set=-all", "--no-new-privs", "--", *bw]
            self.cmd = ["unshare", "--mount", "--propagation", "private", "--", "/bin/sh", "-c", _STAGE_SH,
                        "labsuite-sandbox", *stage_pairs, "--", *bw]
        else:
            self.cmd = bw

    def __exit__(self, *exc) -> None:
        for fd in self.fds:
            os.close(fd)
        self.fds = []
        if self.stage:
            # rmdir only, never a recursive delete: should a staged bind mount ever be visible here, removing
            # an empty mount point fails instead of deleting the interpreter's files
            for entry in os.scandir(self.stage):
                try:
                    os.rmdir(entry.path)
                except OSError:
                    pass
            try:
                os.rmdir(self.stage)
            except OSError:
                pass
            self.stage = None
        if self._uid_fd is not None:
            _release_uid(self.uid, self._uid_fd)
            self._uid_fd = None


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


# -- the session -------------------------------------------------------------------------------------------
@lru_cache(maxsize=1)
def _world_readable_python() -> bool:
    """Whether an unprivileged uid can run this interpreter (unsafe mode's uid drop)."""
    return all(_traversable(os.path.realpath(p)) for p in {sys.base_prefix, sys.prefix, os.path.dirname(os.__file__)})


class ControllerSession:
    """A running controller process; use as a context manager (the sandbox is always torn down on exit).

    Parameters
    ----------
    controller_file : Path
        ``controller.py`` or ``controller.fmu`` (copied into the sandbox's work directory).
    controls : sequence of str
        Names of the control inputs the controller must return.
    limits : SandboxLimits
        Resource limits and isolation options.
    student_id : str
        Used only to spread the sandbox uids.
    """

    def __init__(self, controller_file: Path, *, controls, limits: SandboxLimits | None = None,
                 student_id: str = ""):
        self.controller_file = Path(controller_file)
        self.controls = list(controls)
        self.limits = limits or SandboxLimits()
        self.student_id = student_id
        self.proc: subprocess.Popen | None = None
        self.refused: ControllerFailure | None = None
        self.uid: int | None = None
        self._buf = b""
        self._t_start = 0.0
        self._launch: _Launch | None = None
        self._tmp = tempfile.mkdtemp(prefix="labsuite-grade-")
        self._stderr_path = Path(self._tmp) / "stderr.txt"
        # 0600 in a 0700 directory: the sandbox writes through the inherited fd but cannot reopen the file
        self._stderr = open(os.open(self._stderr_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600), "wb")  # noqa: SIM115
        iso = isolation_status()
        self.isolation = iso.summary(unsafe=self.limits.unsafe_no_isolation and not iso.available)

    # -- lifecycle ---------------------------------------------------------------------
    def __enter__(self) -> ControllerSession:
        iso = isolation_status()
        kind = "fmu" if self.controller_file.suffix == ".fmu" else "py"
        try:
            if iso.available:
                try:
                    self._start_sandboxed(iso, kind)
                except (OSError, subprocess.SubprocessError) as exc:  # fail closed, with the reason
                    self.refused = ControllerFailure(f"NOT GRADED: the sandbox could not be started on this machine "
                                                     f"({exc})", kind="isolation")
            elif not self.limits.unsafe_no_isolation:
                self.refused = ControllerFailure(f"NOT GRADED: the grader cannot isolate student code on this "
                                                 f"machine ({iso.problem})", kind="isolation")
            elif kind == "fmu" and not (os.geteuid() == 0 and _world_readable_python()) \
                    and not self.limits.allow_native_same_uid:
                self.refused = ControllerFailure(
                    "controller.fmu holds native code, which this grader runs without the OS sandbox only under "
                    "an unprivileged uid (not available here); submit controller.py, or the instructor can allow "
                    "it with --allow-native-fmu", kind="refused")
            else:
                self._start_unsafe(kind)
        except BaseException:
            self.__exit__()
            raise
        self._t_start = time.monotonic()
        return self

    def _runner_args(self, workdir: str, kind: str, sys_path) -> dict:
        lim = self.limits
        return {"workdir": workdir, "file": self.controller_file.name, "kind": kind, "controls": self.controls,
                "cpu_s": int(lim.cpu_s), "memory_bytes": int(lim.memory_bytes), "file_bytes": int(lim.file_bytes),
                "nproc": int(lim.nproc), "nofile": int(lim.nofile), "hook": bool(lim.python_hook),
                "path": list(sys_path), "uid": None, "gid": None}

    def _start_sandboxed(self, iso: Isolation, kind: str) -> None:
        _, sys_path, _ = _python_view(self.limits.expose_labsuite)
        args = self._runner_args(WORKDIR, kind, sys_path)
        argv = ["-I", "-S", _RUNNER_IN, json.dumps(args)]
        self._launch = _Launch(iso, self.limits, files={self.controller_file.name: self.controller_file.read_bytes()},
                               argv=argv, uid_hint=self.student_id).__enter__()
        self.uid = self._launch.uid if iso.mode == "root" else None
        self.proc = subprocess.Popen(self._launch.cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=self._stderr, cwd="/", env=self._launch.env, pass_fds=self._launch.fds,
                                     start_new_session=True, close_fds=True)
        for fd in self._launch.fds:  # the sandbox holds its copies; the controller bytes are not kept open here
            os.close(fd)
        self._launch.fds = []

    def _start_unsafe(self, kind: str) -> None:
        work = Path(self._tmp) / "work"
        work.mkdir()
        shutil.copyfile(self.controller_file, work / self.controller_file.name)
        drop = os.geteuid() == 0 and _world_readable_python()
        if drop:
            os.chown(work, NOBODY_UID, NOBODY_UID)
            os.chown(work / self.controller_file.name, NOBODY_UID, NOBODY_UID)
            os.chmod(self._tmp, 0o711)
        args = self._runner_args(str(work), kind, [])
        args["uid"] = args["gid"] = NOBODY_UID if drop else None
        args["hook"] = True  # the only barrier left in unsafe mode
        cmd = [sys.executable, "-I", str(_RUNNER), json.dumps(args)]
        if _unshare_net_works():
            cmd = [shutil.which("unshare"), "-n", "--", *cmd]
        env = dict(_SANDBOX_ENV, HOME=str(work), TMPDIR=str(work))
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._stderr,
                                     cwd=str(work), env=env, start_new_session=True, close_fds=True)

    def __exit__(self, *exc) -> None:
        if self.proc is not None and self.proc.poll() is None:
            try:  # a polite end first: the runner exits, bwrap's init reaps everything left in its namespace
                self.proc.stdin.write(b'{"cmd": "close"}\n')
                self.proc.stdin.close()
                self.proc.wait(timeout=0.5)
            except (OSError, ValueError, subprocess.TimeoutExpired):
                pass
        self.kill()
        self._stderr.close()
        if self._launch is not None:
            self._launch.__exit__()  # releases the uid only after the sweep in kill() found nothing left
            self._launch = None
        shutil.rmtree(self._tmp, ignore_errors=True)

    def kill(self) -> None:
        """Kill the sandbox (``bwrap`` and with it the whole PID namespace) and, as root, every process left
        with the sandbox uid; idempotent."""
        if self.proc is None:
            return
        if self.proc.poll() is None:
            # SIGKILL bwrap's child first (the sandbox's PID 1: the kernel then kills its whole namespace) so that
            # bwrap reaps it; then bwrap's own process group
            for child in _children(self.proc.pid):
                try:
                    os.kill(child, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
            try:
                self.proc.wait(timeout=2)
            except subprocess.TimeoutExpired:
                pass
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
                try:
                    pipe.close()
                except OSError:
                    pass
        if self.uid is not None:
            deadline = time.monotonic() + 5.0
            while (left := sandbox_processes(self.uid)) and time.monotonic() < deadline:
                for pid in left:
                    try:
                        os.kill(pid, signal.SIGKILL)
                    except (ProcessLookupError, PermissionError):
                        pass
                time.sleep(0.01)

    def stderr_tail(self) -> str:
        """The last :attr:`SandboxLimits.stderr_bytes` of the controller's output."""
        try:
            self._stderr.flush()
            with open(self._stderr_path, "rb") as fh:
                fh.seek(0, os.SEEK_END)
                size = fh.tell()
                fh.seek(max(0, size - self.limits.stderr_bytes))
                data = fh.read()
        except (OSError, ValueError):
            return ""
        return data.decode("utf-8", "replace")

    # -- protocol ----------------------------------------------------------------------
    def _request(self, obj, *, timeout_s: float) -> dict:
        if self.refused:
            raise self.refused
        assert self.proc is not None
        left = self.limits.wall_s - (time.monotonic() - self._t_start)
        if left <= 0:
            self.kill()
            raise ControllerFailure(f"wall-time budget of {self.limits.wall_s:g} s exhausted", kind="timeout")
        try:
            self.proc.stdin.write((json.dumps(obj) + "\n").encode())
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError, ValueError):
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
            if not isinstance(reply, dict):
                raise ValueError
        except ValueError:
            self.kill()
            raise ControllerFailure("protocol violation: the runner's reply is not a JSON object",
                                    kind="protocol") from None
        if "error" in reply:
            tb = str(reply.get("traceback", ""))[:2000]
            raise ControllerFailure(f"{str(reply['error'])[:500]} (while {str(reply.get('where', '?'))[:80]})"
                                    + (f"\n{tb}" if tb else ""), kind="error")
        return reply

    def _died(self) -> ControllerFailure:
        assert self.proc is not None
        try:
            rc = self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:  # pragma: no cover
            self.kill()
            rc = self.proc.returncode
        reason = {-signal.SIGKILL: "killed (SIGKILL: memory or CPU limit)", -signal.SIGXCPU: "CPU-time limit exceeded",
                  -signal.SIGXFSZ: "file-size limit exceeded", -signal.SIGSEGV: "segmentation fault",
                  128 + signal.SIGKILL: "killed (SIGKILL: memory or CPU limit, or it killed itself)",
                  128 + signal.SIGXCPU: "CPU-time limit exceeded", 128 + signal.SIGXFSZ: "file-size limit exceeded",
                  128 + signal.SIGSEGV: "segmentation fault", 128 + signal.SIGSYS: "forbidden system call"}
        why = reason.get(rc, f"exit status {rc}")
        tail = self.stderr_tail().strip().splitlines()[-3:]
        return ControllerFailure(f"controller process died: {why}" + (f"; last output: {' | '.join(tail)}"
                                                                       if tail else ""), kind="crash")

    def init(self, info: dict) -> None:
        """Load (first call) or re-create (later calls) the controller with ``info``."""
        self._request({"cmd": "init", "info": info}, timeout_s=self.limits.init_wall_s)

    def step(self, t_s: float, y: dict[str, float]) -> dict[str, float]:
        """Send one sample of measurements; return the controls (validated finite by the runner)."""
        u = self._request({"cmd": "step", "t_s": t_s, "y": y}, timeout_s=self.limits.step_wall_s).get("u")
        # the reply comes from inside the sandbox: trust nothing about it
        ok = isinstance(u, dict) and all(isinstance(u.get(c), int | float) and not isinstance(u.get(c), bool)
                                         and math.isfinite(u[c]) for c in self.controls)
        if not ok:
            self.kill()
            raise ControllerFailure("protocol violation: the reply does not hold a finite number for every control "
                                    f"({', '.join(self.controls)})", kind="protocol")
        return {c: float(u[c]) for c in self.controls}
