"""Safe output directories and files: labsuite never deletes or overwrites what it did not write.

Every directory labsuite writes as an output (``--out DIR`` of ``report``, ``run``, ``build-fmus``,
``assignment make``, ``grade`` ...) carries a marker file, :data:`MARKER_NAME`, holding its manifest:
the files labsuite wrote there and their SHA-256. The rules (one place, used by every command):

* a missing or empty directory may be written; a non-empty directory without a marker (a folder of
  the user's, the current directory, ``$HOME`` ...) is refused with an :class:`~labsuite.errors.InputError`
  naming the path and what to do;
* an existing regular file given as a directory, or a path under a regular file, is refused;
* replacing a previous output removes only the files its manifest lists (and still has the recorded
  hash); files the user added, or changed, are kept and reported;
* writes are atomic per file: the new output is rendered into a temporary directory next to the
  target (same file system), then each file is renamed into place; a user's directory is never
  renamed or replaced as a whole;
* a failing file-system operation (read-only file system, permission denied, no space) becomes an
  :class:`~labsuite.errors.InputError` naming the path, not a traceback.

Single-file outputs (``simulate --out run.csv``, ``export-controller --out c.fmu``, ``experiments --copy
--to my.toml``) are written atomically (temporary file + rename); an existing file is replaced only
when the caller recognises it as one labsuite wrote (``is_ours``), otherwise refused.

Temporary directories are named ``.<target>.labsuite-tmp-<pid>-<random>``; one left by a killed
run (its pid no longer alive) is removed by the next run writing next to it
(:func:`clean_stale_temp_dirs`).

Imports the standard library and :mod:`labsuite.errors` only, so every layer may use it.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from labsuite.errors import InputError

__all__ = ["MARKER_NAME", "MARKER_SCHEMA", "TEMP_TAG", "OutputWrite", "StagedOutput", "check_output_dir",
           "claim_output_dir", "staged_output_dir", "read_manifest", "check_output_file", "write_output_file",
           "clean_stale_temp_dirs", "pid_alive", "file_sha256", "prepare_output_files", "record_output_files"]

#: Name of the marker file (with the manifest) of a labsuite output directory.
MARKER_NAME = ".labsuite-output.json"
#: Version tag of the marker's layout.
MARKER_SCHEMA = "labsuite-output/1"
#: Part of the name of every temporary directory/file this module creates.
TEMP_TAG = ".labsuite-tmp-"


def file_sha256(path: str | Path) -> str:
    """SHA-256 (hex) of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists (a zombie counts as dead)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # Linux: a zombie (killed, not yet reaped) is not alive
        with open(f"/proc/{pid}/stat", encoding="ascii", errors="replace") as fh:
            return fh.read().rsplit(")", 1)[-1].split()[0] != "Z"
    except OSError:
        return True


def _os_problem(option: str, path: Path, exc: OSError) -> InputError:
    """An OSError of a file-system operation as the user's problem (named path, reason, what to do)."""
    reason = exc.strerror or str(exc)
    if exc.errno == errno.EROFS:
        hint = "the file system is read-only; choose a writable location"
    elif exc.errno in (errno.EACCES, errno.EPERM):
        hint = "no permission to write there; choose a directory you can write"
    elif exc.errno == errno.ENOSPC:
        hint = "the disk is full; free space or choose another location"
    elif exc.errno == errno.ENOTDIR:
        hint = "a part of the path is a regular file, not a directory"
    else:
        hint = "choose another location"
    where = f" ('{exc.filename}')" if exc.filename and str(exc.filename) != str(path) else ""
    return InputError(f"{option} '{path}': cannot write there: {reason}{where}; {hint}")


def _file_in_path(path: Path) -> Path | None:
    """The first existing ancestor of ``path`` that is not a directory (None if there is none)."""
    for parent in path.parents:
        if parent.exists():
            return None if parent.is_dir() else parent
        if parent.is_symlink():  # dangling link
            return parent
    return None


def read_manifest(directory: str | Path) -> dict[str, Any] | None:
    """The marker of a labsuite output directory, or None when absent or unreadable."""
    try:
        data = json.loads((Path(directory) / MARKER_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("schema") != MARKER_SCHEMA or not isinstance(data.get("files"), dict):
        return None
    return data


def _looks_like_old_output(directory: Path, entries: list[str]) -> bool:
    """A report or experiment folder written before labsuite marked its outputs (for the message only)."""
    try:
        if "results.json" in entries and "report.html" in entries:
            return json.loads((directory / "results.json").read_text(encoding="utf-8")).get("schema", "").startswith(
                "labsuite-report/")
        return all((directory / e / "result.json").is_file() for e in entries)
    except (OSError, ValueError, AttributeError):
        return False


def check_output_dir(path: str | Path, *, option: str = "--out") -> Path:
    """Check that ``path`` may be written as a labsuite output directory (nothing is created).

    Parameters
    ----------
    path : path
        The directory.
    option : str
        The command-line option (or field) that named it, for the message.

    Returns
    -------
    pathlib.Path
        The absolute path.

    Raises
    ------
    InputError
        ``path`` is a regular file, lies under a regular file, or is a non-empty directory without a
        labsuite marker.
    """
    given = Path(path)
    target = given.absolute()
    blocker = _file_in_path(target)
    if blocker is not None:
        raise InputError(f"{option} '{given}': '{blocker}' is a regular file, not a directory; "
                         "choose a directory path")
    if target.exists() or target.is_symlink():
        if not target.is_dir():
            raise InputError(f"{option} '{given}': is an existing file, not a directory; labsuite never replaces "
                             "it: give a new or empty directory (or a previous labsuite output)")
        try:  # labsuite's own temporary entries (a run in progress, or a killed one) do not count
            entries = [e for e in os.listdir(target) if TEMP_TAG not in e]
        except OSError as exc:
            raise _os_problem(option, given, exc) from None
        if entries and MARKER_NAME not in entries:
            shown = ", ".join(sorted(entries)[:5]) + (", ..." if len(entries) > 5 else "")
            legacy = (" (it looks like the output of an older labsuite, which wrote no marker: delete it if it is "
                      "yours to delete)" if _looks_like_old_output(target, entries) else "")
            raise InputError(f"{option} '{given}': the directory is not empty ({len(entries)} entries: {shown}) and "
                             f"is not a previous labsuite output (no {MARKER_NAME}){legacy}; labsuite never deletes "
                             "or overwrites files it did not write: give a new or empty directory")
        if entries and read_manifest(target) is None:
            raise InputError(f"{option} '{given}': its {MARKER_NAME} is unreadable, so labsuite cannot tell which "
                             "files it wrote; give a new or empty directory (or remove the broken marker)")
    return target


def _write_marker(directory: Path, files: Mapping[str, str], *, command: str,
                  pending: Mapping[str, str] | None = None) -> None:
    data = {"schema": MARKER_SCHEMA, "command": command,
            "written_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "files": dict(sorted(files.items()))}
    if pending:
        data["pending"] = dict(sorted(pending.items()))
    _atomic_text(directory / MARKER_NAME, json.dumps(data, indent=1, sort_keys=True) + "\n")


def _atomic_text(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}{TEMP_TAG}{os.getpid()}-")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.chmod(tmp, 0o644)  # mkstemp's 0600 would be the file's mode
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def claim_output_dir(path: str | Path, *, option: str = "--out", command: str = "labsuite") -> Path:
    """Check ``path`` (:func:`check_output_dir`), create it and mark it as a labsuite output.

    For directories whose files are written by other code (grading, per-experiment sub-directories):
    the marker keeps its previous manifest (new files are not listed; they are never removed by
    :func:`staged_output_dir`'s cleanup, which only removes listed files).

    Returns
    -------
    pathlib.Path
        The absolute path (existing, marked).

    Raises
    ------
    InputError
        As :func:`check_output_dir`, or when the directory cannot be created or written.
    """
    target = check_output_dir(path, option=option)
    try:
        target.mkdir(parents=True, exist_ok=True)
        if read_manifest(target) is None:
            _write_marker(target, {}, command=command)
    except OSError as exc:
        raise _os_problem(option, Path(path), exc) from None
    return target


@dataclass(frozen=True)
class OutputWrite:
    """What :func:`staged_output_dir` did.

    Parameters
    ----------
    directory : pathlib.Path
        The output directory.
    written : tuple of str
        Files written (relative paths).
    removed : tuple of str
        Files of the previous output (listed in its manifest) that the new one no longer has.
    kept : tuple of str
        Files in the directory that labsuite did not write (or that were changed since): kept untouched.
    """

    directory: Path
    written: tuple[str, ...]
    removed: tuple[str, ...] = ()
    kept: tuple[str, ...] = ()

    def summary(self) -> str:
        """One line for the terminal about the files kept (empty when none)."""
        if not self.kept:
            return ""
        shown = ", ".join(self.kept[:5]) + (", ..." if len(self.kept) > 5 else "")
        return (f"kept {len(self.kept)} file(s) in {self.directory} that labsuite did not write (or that were "
                f"changed): {shown}")


@dataclass
class StagedOutput:
    """A temporary directory to write an output into; see :func:`staged_output_dir`.

    Attributes
    ----------
    path : pathlib.Path
        Where to write the files (same file system as the target).
    target : pathlib.Path
        The output directory.
    result : OutputWrite or None
        Set when the output has been moved into place.
    """

    path: Path
    target: Path
    result: OutputWrite | None = field(default=None)


def _walk_files(root: Path) -> dict[str, Path]:
    out = {}
    for dirpath, _dirs, files in os.walk(root):
        for name in files:
            p = Path(dirpath) / name
            out[p.relative_to(root).as_posix()] = p
    return out


def _is_listed_and_unchanged(path: Path, rel: str, manifest: Mapping[str, Any]) -> bool:
    ok = {manifest["files"].get(rel), (manifest.get("pending") or {}).get(rel)} - {None}
    if not ok or not path.is_file() or path.is_symlink():
        return False
    return file_sha256(path) in ok


def _commit(stage: Path, target: Path, *, option: str, command: str) -> OutputWrite:
    new = _walk_files(stage)
    new.pop(MARKER_NAME, None)
    new_sha = {rel: file_sha256(p) for rel, p in new.items()}
    check_output_dir(target, option=option)  # again: the directory may have changed while rendering
    target.mkdir(parents=True, exist_ok=True)
    manifest = read_manifest(target) or {"files": {}}
    old = dict(manifest["files"])
    conflicts = []
    for rel in sorted(new):
        dest = target / rel
        blocker = next((q for q in [*reversed(Path(rel).parents[:-1])] if (target / q).exists()
                        and not (target / q).is_dir()), None)
        if blocker is not None:
            conflicts.append(f"'{target / blocker}' is a file of yours where labsuite writes a directory")
        elif dest.is_dir() and not dest.is_symlink():
            conflicts.append(f"'{dest}' is a directory where labsuite writes a file")
        elif (dest.exists() or dest.is_symlink()) and not _is_listed_and_unchanged(dest, rel, manifest):
            conflicts.append(f"'{dest}' exists and was not written by labsuite (or was changed since)")
    if conflicts:
        raise InputError([f"{option} '{target}': {c}; labsuite never overwrites it: move it away or choose "
                          "another directory" for c in conflicts])
    # The marker lists every file labsuite may have written, before the first rename: a crash in
    # between leaves a directory the next run still recognises (either hash accepted).
    _write_marker(target, old | new_sha, command=command,
                  pending={rel: old[rel] for rel in new_sha if rel in old and old[rel] != new_sha[rel]})
    for rel, src in sorted(new.items()):
        dest = target / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.replace(src, dest)
    removed, kept_changed = [], []
    for rel in sorted(set(old) - set(new)):
        p = target / rel
        if not (p.exists() or p.is_symlink()):
            continue
        if _is_listed_and_unchanged(p, rel, manifest):
            p.unlink()
            removed.append(rel)
            for parent in Path(rel).parents[:-1]:  # empty directories labsuite's files lived in
                with contextlib.suppress(OSError):
                    (target / parent).rmdir()
        else:
            kept_changed.append(rel)
    _write_marker(target, new_sha, command=command)
    users = sorted(rel for rel in set(_walk_files(target)) - set(new_sha) - {MARKER_NAME} - set(kept_changed)
                   if TEMP_TAG not in rel)
    return OutputWrite(directory=target, written=tuple(sorted(new_sha)), removed=tuple(removed),
                       kept=tuple(sorted(kept_changed + users)))


@contextlib.contextmanager
def staged_output_dir(path: str | Path, *, option: str = "--out", command: str = "labsuite"
                      ) -> Iterator[StagedOutput]:
    """Write an output directory safely: yield a temporary directory, then move its files into ``path``.

    The target is checked first (:func:`check_output_dir`), so a refused directory costs nothing.
    When the block completes, each file is renamed into ``path`` (created if needed); files of the
    previous labsuite output that the new one does not have are removed (only those listed in its
    manifest and unchanged); anything else in ``path`` is kept (``result.kept``). If the block
    raises, the target is untouched and the temporary directory removed.

    Parameters
    ----------
    path : path
        The output directory.
    option : str
        Command-line option that named it (for messages).
    command : str
        Recorded in the marker.

    Yields
    ------
    StagedOutput
        ``.path`` to write into; ``.result`` (:class:`OutputWrite`) set on success.

    Raises
    ------
    InputError
        Refused target (see :func:`check_output_dir`), a file of the user's in the way, or a
        file-system failure (read-only, permission, no space), naming the path.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp()) / "out"
    >>> with staged_output_dir(d) as stage:
    ...     _ = (stage.path / "a.txt").write_text("hi")
    >>> stage.result.written
    ('a.txt',)
    """
    given = Path(path)
    if Path(given).is_dir():
        clean_stale_temp_dirs(given)  # a staging directory a killed run left inside the target
    target = check_output_dir(given, option=option)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = _staging_dir(target)
    except OSError as exc:
        raise _os_problem(option, given, exc) from None
    stage = StagedOutput(path=tmp, target=target)
    try:
        yield stage
        try:
            stage.result = _commit(tmp, target, option=option, command=command)
        except OSError as exc:
            raise _os_problem(option, given, exc) from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _staging_dir(target: Path) -> Path:
    """A temporary directory on the target's file system: next to it, or inside an existing target when
    the parent is not writable or on another file system (``--out .`` in a home directory, a mount point)."""
    parent = target.parent
    inside = target.is_dir() and (not os.access(parent, os.W_OK)
                                  or os.stat(parent).st_dev != os.stat(target).st_dev)
    where = target if inside else parent
    clean_stale_temp_dirs(where)
    try:
        return Path(tempfile.mkdtemp(prefix=f".{target.name}{TEMP_TAG}{os.getpid()}-", dir=where))
    except OSError:
        if where is target or not target.is_dir():
            raise
        return Path(tempfile.mkdtemp(prefix=f".{target.name}{TEMP_TAG}{os.getpid()}-", dir=target))


def _stale_temp(name: str) -> bool:
    """Whether ``name`` is a temporary entry of this module whose owner process is dead."""
    _, tag, rest = name.partition(TEMP_TAG)
    pid_text = rest.split("-", 1)[0]
    return bool(tag) and pid_text.isdigit() and not pid_alive(int(pid_text))


def clean_stale_temp_dirs(directory: str | Path) -> list[Path]:
    """Remove temporary entries of labsuite runs that died (name ``*.labsuite-tmp-<pid>-*``, pid dead).

    Only entries this module names (:data:`TEMP_TAG` followed by the owner's pid) are considered; an
    entry whose owner is alive (another run in progress) is left alone.

    Returns
    -------
    list of pathlib.Path
        What was removed.
    """
    removed = []
    try:
        entries = list(os.scandir(directory))
    except OSError:
        return removed
    for entry in entries:
        if not _stale_temp(entry.name):
            continue
        try:
            if entry.is_dir(follow_symlinks=False):
                shutil.rmtree(entry.path)
            else:
                os.unlink(entry.path)
            removed.append(Path(entry.path))
        except OSError:
            pass
    return removed


def check_output_file(path: str | Path, *, option: str = "--out",
                      is_ours: Callable[[Path], bool] | None = None) -> Path:
    """Check that the file ``path`` may be written (nothing is created).

    Parameters
    ----------
    path : path
        The file.
    option : str
        The command-line option that named it.
    is_ours : callable, optional
        ``is_ours(path) -> bool``: whether an existing file is one labsuite wrote (then it may be
        replaced). Without it, an existing file is always refused.

    Returns
    -------
    pathlib.Path
        The absolute path.

    Raises
    ------
    InputError
        ``path`` is a directory, lies under a regular file, or exists and is not labsuite's.
    """
    given = Path(path)
    target = given.absolute()
    blocker = _file_in_path(target)
    if blocker is not None:
        raise InputError(f"{option} '{given}': '{blocker}' is a regular file, not a directory; "
                         "choose a path in a directory")
    if target.is_dir():
        raise InputError(f"{option} '{given}': is a directory; give a file name")
    if target.exists() or target.is_symlink():
        ours = False
        if is_ours is not None and target.is_file() and not target.is_symlink():
            try:
                ours = bool(is_ours(target))
            except Exception:  # noqa: BLE001 - an unreadable file is not recognised as ours
                ours = False
        if not ours:
            raise InputError(f"{option} '{given}': the file exists already and was not written by labsuite; it is "
                             "never overwritten: choose another name, or move or delete it first")
    return target


def write_output_file(path: str | Path, write: Callable[[Path], Any], *, option: str = "--out",
                      is_ours: Callable[[Path], bool] | None = None, create_parents: bool = True) -> Path:
    """Write one file atomically: ``write(tmp_path)`` then rename onto ``path``.

    Parameters
    ----------
    path : path
        The file.
    write : callable
        ``write(tmp_path)`` writes the content to ``tmp_path`` (same directory, same suffix).
    option : str
        The command-line option that named it.
    is_ours : callable, optional
        See :func:`check_output_file`.
    create_parents : bool
        Create missing directories (else a missing directory is an :class:`InputError`).

    Returns
    -------
    pathlib.Path
        The absolute path written.

    Raises
    ------
    InputError
        Refused (see :func:`check_output_file`), a missing directory (``create_parents=False``), or
        a file-system failure, naming the path.
    """
    given = Path(path)
    target = check_output_file(given, option=option, is_ours=is_ours)
    if not target.parent.exists() and not create_parents:
        raise InputError(f"{option} '{given}': the directory '{given.parent}' does not exist; create it first or "
                         "choose another path")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        clean_stale_temp_dirs(target.parent)
        fd, tmp_name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.stem}{TEMP_TAG}{os.getpid()}-",
                                        suffix=target.suffix)
        os.close(fd)
    except OSError as exc:
        raise _os_problem(option, given, exc) from None
    tmp = Path(tmp_name)
    try:
        write(tmp)
        check_output_file(given, option=option, is_ours=is_ours)  # again: it may have appeared meanwhile
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    except OSError as exc:
        raise _os_problem(option, given, exc) from None
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()
    return target


def prepare_output_files(directory: str | Path, names: Sequence[str], *, option: str = "--out",
                         command: str = "labsuite") -> Path:
    """Prepare a directory that receives a few named files of labsuite's (e.g. ``grade --out``).

    The directory may hold other files (Gradescope's ``grader.log``): only ``names`` are checked, each
    absent or written by labsuite before (listed in the marker, unchanged). Call
    :func:`record_output_files` once they are written.

    Returns
    -------
    pathlib.Path
        The absolute directory (created).

    Raises
    ------
    InputError
        The path is a file or lies under one, one of ``names`` exists and is not labsuite's, or the
        directory cannot be created.
    """
    given = Path(directory)
    target = given.absolute()
    blocker = target if target.exists() and not target.is_dir() else _file_in_path(target)
    if blocker is not None:
        raise InputError(f"{option} '{given}': '{blocker}' is a regular file, not a directory; choose a directory")
    manifest = read_manifest(target) or {"files": {}}
    theirs = [n for n in names if ((target / n).exists() or (target / n).is_symlink())
              and not _is_listed_and_unchanged(target / n, n, manifest)]
    if theirs:
        raise InputError([f"{option} '{given}': '{target / n}' exists and was not written by labsuite (or was "
                          "changed since); labsuite never overwrites it: move it away or choose another directory"
                          for n in theirs])
    try:
        target.mkdir(parents=True, exist_ok=True)
        if not os.access(target, os.W_OK):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(target))
    except OSError as exc:
        raise _os_problem(option, given, exc) from None
    return target


def record_output_files(directory: str | Path, names: Sequence[str], *, command: str = "labsuite") -> None:
    """Add the files ``names`` (written by labsuite into ``directory``) to its marker, with their hashes."""
    target = Path(directory)
    manifest = read_manifest(target) or {"files": {}}
    files = dict(manifest["files"])
    files.update({n: file_sha256(target / n) for n in names if (target / n).is_file()})
    _write_marker(target, files, command=manifest.get("command") or command)
