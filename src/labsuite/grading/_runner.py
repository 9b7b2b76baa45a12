"""Sandbox runner: run as a script (``python -I -S /sandbox/runner.py ARGS``) inside the sandbox; never imported.

It runs the student's controller in the sandbox's work directory and speaks a line-delimited JSON protocol
with the grader over its original stdin/stdout (the student's own prints go to stderr). The isolation is the
operating system's (``sandbox.py``: bubblewrap namespaces, an unprivileged uid, read-only mounts, seccomp);
this script only adds what must be set from inside before any student code runs: (1) resource limits (CPU,
address space, file size, processes, open files, no core dumps), (2) ``sys.path`` = the read-only
site-packages the grader exposed (``-S``: no ``.pth`` file is ever executed), and (3) optionally a Python audit
hook (PEP 578) that refuses process creation, sockets, ``ctypes`` and file access outside the work directory
with a readable message. The hook is a courtesy, not a boundary: student code can switch it off, and the
attack tests show that nothing depends on it. In ``--unsafe-no-isolation`` mode the same script is started
as a plain process (then it also drops to uid ``nobody`` when started as root and the interpreter allows it).
The controller only ever receives the measurements of one sample (``t_s`` and ``y``) and returns ``u``; the
plant is stepped by the grader.

Protocol (one JSON object per line)::

    grader -> runner  {"cmd": "init", "info": {...}}          runner -> {"ok": true}
    grader -> runner  {"cmd": "step", "t_s": t, "y": {...}}    runner -> {"u": {...}}
    grader -> runner  {"cmd": "close"}
    any failure                                                runner -> {"error": "...", "where": "..."}
"""

import json
import math
import os
import sys
import traceback


def _limits(args):
    import resource

    cpu = int(args["cpu_s"])
    resource.setrlimit(resource.RLIMIT_CPU, (cpu, cpu + 1))
    resource.setrlimit(resource.RLIMIT_AS, (int(args["memory_bytes"]),) * 2)
    resource.setrlimit(resource.RLIMIT_FSIZE, (int(args["file_bytes"]),) * 2)
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    nofile = int(args.get("nofile", 64))
    resource.setrlimit(resource.RLIMIT_NOFILE, (nofile, nofile))
    if os.geteuid() == 0 and args.get("uid") is not None:
        os.setgroups([])
        os.setgid(int(args["gid"]))
        os.setuid(int(args["uid"]))
    nproc = int(args["nproc"])
    resource.setrlimit(resource.RLIMIT_NPROC, (nproc, nproc))


def _install_hook(workdir):
    real = os.path.realpath
    roots_read = {real(p) for p in (sys.prefix, sys.base_prefix, sys.exec_prefix, os.path.dirname(os.__file__))}
    roots_read |= {real(p) for p in sys.path if p and os.path.isdir(p)}
    roots_read |= {"/usr/lib", "/usr/share/zoneinfo", "/etc/ld.so.cache", "/usr/local/lib"}
    devices = {"/dev/null", "/dev/urandom", "/dev/zero"}
    work = real(workdir)
    blocked = {"os.system", "os.fork", "os.forkpty", "os.exec", "os.posix_spawn", "os.spawn", "subprocess.Popen",
               "socket.__new__", "socket.connect", "socket.bind", "socket.getaddrinfo", "socket.sendto",
               "ctypes.dlopen", "ctypes.dlsym", "os.startfile", "pty.spawn", "sys.remote_exec",
               "os.setuid", "os.chroot", "os.kill", "os.killpg", "signal.pthread_kill",
               "os.link", "os.symlink", "webbrowser.open"}

    def inside(path, roots):
        return any(path == r or path.startswith(r.rstrip("/") + "/") for r in roots)

    def hook(event, args):
        if event in blocked:
            raise PermissionError(f"sandbox: '{event}' is not allowed in a controller")
        if event == "open":
            path, mode, flags = args
            if isinstance(path, int) or path is None:
                return
            p = real(os.fsdecode(path))
            writing = (isinstance(mode, str) and any(c in mode for c in "wax+")) or (
                isinstance(flags, int) and flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_APPEND))
            if inside(p, {work}) or p in devices:
                return
            if not writing and inside(p, roots_read):
                return
            raise PermissionError(f"sandbox: access to '{path}' is not allowed (only the working directory)")
        if event in ("os.listdir", "os.scandir", "os.chdir", "os.remove", "os.rename", "os.rmdir", "os.mkdir",
                     "shutil.rmtree", "os.chmod", "os.chown", "os.truncate", "os.utime"):
            path = args[0] if args else None
            if path is None or isinstance(path, int):
                return
            p = real(os.fsdecode(path))
            if inside(p, {work}) or (event in ("os.listdir", "os.scandir") and inside(p, roots_read)):
                return
            raise PermissionError(f"sandbox: '{event}' on '{path}' is not allowed")

    sys.addaudithook(hook)


def _finite_mapping(value, names, what):
    if not isinstance(value, dict):
        raise TypeError(f"{what} must return a dict {{name: float}}, got {type(value).__name__}")
    out = {}
    missing = [n for n in names if n not in value]
    if missing:
        raise KeyError(f"{what} result lacks {', '.join(missing)} (expected keys {', '.join(names)})")
    for n in names:
        v = float(value[n])
        if not math.isfinite(v):
            raise ValueError(f"{what} returned {n} = {v} (not finite)")
        out[n] = v
    return out


class _PyController:
    def __init__(self, path, info):
        import importlib.util

        spec = importlib.util.spec_from_file_location("student_controller", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        cls = getattr(module, "Controller", None)
        if cls is None:
            raise AttributeError("controller.py defines no class 'Controller'")
        self.cls, self.info = cls, info
        self.obj = cls(dict(info))

    def reset(self):
        self.obj = self.cls(dict(self.info))

    def step(self, t_s, y):
        return self.obj.step(t_s, dict(y))


class _FMUController:
    """A co-simulation FMU with real inputs named like the measurements and outputs named like the controls.

    Extracted and loaded (``dlopen``) by the runner before the audit hook is installed: native code is not
    constrained by the hook, only by the OS-level limits (see ``sandbox.py``, which decides whether an FMU
    may run at all).
    """

    def __init__(self, path):
        from fmpy import extract, instantiate_fmu, read_model_description

        self.md = read_model_description(path)
        if self.md.coSimulation is None:
            raise ValueError("controller.fmu has no co-simulation interface")
        unzip = extract(path, unzipdir=os.path.join(os.path.dirname(path), "fmu"))
        self.fmu = instantiate_fmu(unzip, self.md, fmi_type="CoSimulation")
        self.by_name = {v.name: v for v in self.md.modelVariables}
        self.info = None

    def configure(self, info):
        missing = [n for n in list(info["measured"]) + list(info["controls"]) if n not in self.by_name]
        if missing:
            raise KeyError(f"controller.fmu lacks the variables {', '.join(missing)}")
        self.vr_in = [self.by_name[n].valueReference for n in info["measured"]]
        self.vr_out = [self.by_name[n].valueReference for n in info["controls"]]
        if self.info is not None:
            self.fmu.reset()
        self.info = info
        if hasattr(self.fmu, "setupExperiment"):
            self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        return self

    def reset(self):
        self.configure(self.info)

    def step(self, t_s, y):
        self.fmu.setReal(self.vr_in, [float(y[n]) for n in self.info["measured"]])
        out = self.fmu.getReal(self.vr_out)
        self.fmu.doStep(currentCommunicationPoint=t_s, communicationStepSize=float(self.info["sample_time_s"]))
        return dict(zip(self.info["controls"], out, strict=True))


def main():
    args = json.loads(sys.argv[1])
    proto_in = os.fdopen(os.dup(0), "r", encoding="utf-8")
    proto_out = os.fdopen(os.dup(1), "w", encoding="utf-8")
    devnull = os.open(os.devnull, os.O_RDONLY)
    os.dup2(devnull, 0)
    os.dup2(2, 1)

    def send(obj):
        proto_out.write(json.dumps(obj) + "\n")
        proto_out.flush()

    try:
        _limits(args)
        sys.path.extend(p for p in args.get("path", []) if p not in sys.path)
        os.chdir(args["workdir"])
        import numpy  # noqa: F401  (pre-imported: the hook below would otherwise refuse its C libraries)
        import scipy.linalg  # noqa: F401

        preloaded = _FMUController(os.path.join(args["workdir"], args["file"])) if args["kind"] == "fmu" else None
        import _posixsubprocess

        def _denied(*_a, **_k):
            raise PermissionError("sandbox: process creation is not allowed in a controller")

        if args.get("hook", True):
            _posixsubprocess.fork_exec = _denied  # the one spawn primitive without its own audit event
            _install_hook(args["workdir"])
    except Exception as exc:  # the runner's own setup, or loading a controller FMU
        send({"error": f"sandbox setup failed: {type(exc).__name__}: {exc}"[:500], "where": "setup"})
        return 3
    ctrl = None
    for line in proto_in:
        try:
            msg = json.loads(line)
        except ValueError:
            return 4
        cmd = msg.get("cmd")
        where = cmd
        try:
            if cmd == "init":
                where = "loading/initializing the controller"
                if ctrl is None and preloaded is not None:
                    ctrl = preloaded.configure(msg["info"])
                elif ctrl is None:
                    ctrl = _PyController(os.path.join(args["workdir"], args["file"]), msg["info"])
                else:
                    ctrl.reset()
                send({"ok": True})
            elif cmd == "step":
                where = f"step at t = {msg['t_s']:.4g} s"
                u = ctrl.step(float(msg["t_s"]), msg["y"])
                send({"u": _finite_mapping(u, args["controls"], "Controller.step")})
            elif cmd == "close":
                return 0
        except BaseException as exc:  # report everything the student's code raises (incl. MemoryError)
            tb = traceback.format_exception(type(exc), exc, exc.__traceback__)
            student = [t for t in tb if args["file"] in t]
            send({"error": f"{type(exc).__name__}: {exc}"[:500], "where": where,
                  "traceback": "".join(student[-3:]).replace(args["workdir"] + os.sep, "")[:2000]})
            if isinstance(exc, SystemExit | KeyboardInterrupt):
                return 5
    return 0


if __name__ == "__main__":
    sys.exit(main())
