"""A small seccomp-BPF program for the grading sandbox (loaded by bubblewrap's ``--seccomp FD``).

The sandbox's security does not rest on this filter (namespaces, the unprivileged uid, read-only mounts and
rlimits do); it removes kernel attack surface that a controller never needs. Denied with ``EPERM``:
``ptrace``, ``process_vm_readv/writev``, ``kcmp``, namespace and mount syscalls (``unshare``, ``setns``,
``mount``, ``umount2``, ``pivot_root``, ``chroot``, the new mount API ``open_tree`` .. ``mount_setattr``),
``clone`` with any ``CLONE_NEW*`` flag, ``bpf``, ``perf_event_open``, ``userfaultfd``, the keyring
(``add_key``, ``request_key``, ``keyctl``), module and kexec loading, ``io_uring_*``, ``acct``,
``quotactl``, ``name_to_handle_at``/``open_by_handle_at``, ``personality``, ``swapon/off``, ``reboot``,
and the terminal-injection ioctls ``TIOCSTI``/``TIOCLINUX``. ``clone3`` returns ``ENOSYS`` (its flags live
in memory, which a classic BPF filter cannot read; glibc then falls back to ``clone``, which is checked).
A syscall of a foreign ABI (x32 on x86_64, or another architecture) kills the process.

Only x86_64 and aarch64 are covered (the syscall numbers are per architecture); elsewhere
:func:`sandbox_filter` returns None and the sandbox runs without the filter (the feedback says so).
"""

from __future__ import annotations

import errno
import os
import platform
import struct

__all__ = ["sandbox_filter", "DENIED"]

# BPF opcodes (linux/filter.h) and seccomp return values (linux/seccomp.h)
_LD_W_ABS, _JEQ_K, _JGE_K, _JSET_K, _RET_K = 0x20, 0x15, 0x35, 0x45, 0x06
_RET_ALLOW, _RET_ERRNO, _RET_KILL_PROCESS = 0x7FFF0000, 0x00050000, 0x80000000
_OFF_NR, _OFF_ARCH, _OFF_ARG0, _OFF_ARG1 = 0, 4, 16, 24  # struct seccomp_data (low 32 bits, little endian)
_CLONE_NEW = 0x00020000 | 0x02000000 | 0x04000000 | 0x08000000 | 0x10000000 | 0x20000000 | 0x40000000 | 0x00000080
_TIOCSTI, _TIOCLINUX = 0x5412, 0x541C

#: Denied syscalls by name (documentation and tests); the numbers per architecture are below.
DENIED = ("ptrace", "process_vm_readv", "process_vm_writev", "kcmp", "unshare", "setns", "mount", "umount2",
          "pivot_root", "chroot", "open_tree", "move_mount", "fsopen", "fsconfig", "fsmount", "fspick",
          "mount_setattr", "bpf", "perf_event_open", "userfaultfd", "add_key", "request_key", "keyctl",
          "init_module", "finit_module", "delete_module", "kexec_load", "kexec_file_load", "io_uring_setup",
          "io_uring_enter", "io_uring_register", "acct", "quotactl", "name_to_handle_at", "open_by_handle_at",
          "personality", "swapon", "swapoff", "reboot")

_COMMON_NEW = {"open_tree": 428, "move_mount": 429, "fsopen": 430, "fsconfig": 431, "fsmount": 432, "fspick": 433,
               "mount_setattr": 442, "io_uring_setup": 425, "io_uring_enter": 426, "io_uring_register": 427,
               "clone3": 435}
_ARCHES = {
    "x86_64": (0xC000003E, _COMMON_NEW | {
        "ptrace": 101, "process_vm_readv": 310, "process_vm_writev": 311, "kcmp": 312, "unshare": 272,
        "setns": 308, "mount": 165, "umount2": 166, "pivot_root": 155, "chroot": 161, "bpf": 321,
        "perf_event_open": 298, "userfaultfd": 323, "add_key": 248, "request_key": 249, "keyctl": 250,
        "init_module": 175, "finit_module": 313, "delete_module": 176, "kexec_load": 246, "kexec_file_load": 320,
        "acct": 163, "quotactl": 179, "name_to_handle_at": 303, "open_by_handle_at": 304, "personality": 135,
        "swapon": 167, "swapoff": 168, "reboot": 169, "clone": 56, "ioctl": 16}),
    "aarch64": (0xC00000B7, _COMMON_NEW | {
        "ptrace": 117, "process_vm_readv": 270, "process_vm_writev": 271, "kcmp": 272, "unshare": 97,
        "setns": 268, "mount": 40, "umount2": 39, "pivot_root": 41, "chroot": 51, "bpf": 280,
        "perf_event_open": 241, "userfaultfd": 282, "add_key": 217, "request_key": 218, "keyctl": 219,
        "init_module": 105, "finit_module": 273, "delete_module": 106, "kexec_load": 104, "kexec_file_load": 294,
        "acct": 89, "quotactl": 60, "name_to_handle_at": 264, "open_by_handle_at": 265, "personality": 92,
        "swapon": 224, "swapoff": 225, "reboot": 142, "clone": 220, "ioctl": 29}),
}


def _assemble(arch_id: int, nrs: dict[str, int], *, x32_guard: bool) -> bytes:
    """Assemble the filter; jumps are resolved to three shared return blocks at the end."""
    prog: list[tuple[int, int | str, int | str, int]] = []  # (code, jt, jf, k); jt/jf: offset or label

    def emit(code, k, jt=0, jf=0):
        prog.append((code, jt, jf, k))

    emit(_LD_W_ABS, _OFF_ARCH)
    emit(_JEQ_K, arch_id, 1, 0)
    emit(_RET_K, _RET_KILL_PROCESS)
    emit(_LD_W_ABS, _OFF_NR)
    if x32_guard:  # x32 syscalls have bit 30 set
        emit(_JGE_K, 0x40000000, "kill", 0)
    for name in DENIED:
        emit(_JEQ_K, nrs[name], "eperm", 0)
    emit(_JEQ_K, nrs["clone3"], "enosys", 0)
    emit(_JEQ_K, nrs["clone"], "clone", 0)
    emit(_JEQ_K, nrs["ioctl"], "ioctl", 0)
    emit(_RET_K, _RET_ALLOW)
    labels = {"clone": len(prog)}
    emit(_LD_W_ABS, _OFF_ARG0)
    emit(_JSET_K, _CLONE_NEW, "eperm", 0)
    emit(_RET_K, _RET_ALLOW)
    labels["ioctl"] = len(prog)
    emit(_LD_W_ABS, _OFF_ARG1)
    emit(_JEQ_K, _TIOCSTI, "eperm", 0)
    emit(_JEQ_K, _TIOCLINUX, "eperm", 0)
    emit(_RET_K, _RET_ALLOW)
    labels["eperm"] = len(prog)
    emit(_RET_K, _RET_ERRNO | errno.EPERM)
    labels["enosys"] = len(prog)
    emit(_RET_K, _RET_ERRNO | errno.ENOSYS)
    labels["kill"] = len(prog)
    emit(_RET_K, _RET_KILL_PROCESS)
    out = bytearray()
    for i, (code, jt, jf, k) in enumerate(prog):
        jt = labels[jt] - i - 1 if isinstance(jt, str) else jt
        jf = labels[jf] - i - 1 if isinstance(jf, str) else jf
        if not (0 <= jt <= 255 and 0 <= jf <= 255):  # pragma: no cover - the program is far below 255 entries
            raise ValueError("seccomp program too long for 8-bit jumps")
        out += struct.pack("=HBBI", code, jt, jf, k)
    return bytes(out)


def sandbox_filter(machine: str | None = None) -> bytes | None:
    """The compiled filter (``struct sock_filter`` array, native byte order) for ``machine``, or None.

    Parameters
    ----------
    machine : str, optional
        ``platform.machine()`` value (default: this machine); ``"x86_64"``/``"amd64"`` or
        ``"aarch64"``/``"arm64"``.
    """
    machine = (machine or platform.machine()).lower()
    machine = {"amd64": "x86_64", "arm64": "aarch64"}.get(machine, machine)
    if machine not in _ARCHES or os.name != "posix":
        return None
    arch_id, nrs = _ARCHES[machine]
    return _assemble(arch_id, nrs, x32_guard=machine == "x86_64")
