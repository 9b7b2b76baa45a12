"""labsuite.outputs: an output never deletes or overwrites what labsuite did not write."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys

import pytest

from labsuite import outputs
from labsuite.errors import InputError
from labsuite.outputs import (
    MARKER_NAME,
    check_output_dir,
    check_output_file,
    claim_output_dir,
    clean_stale_temp_dirs,
    prepare_output_files,
    record_output_files,
    staged_output_dir,
    write_output_file,
)


def _precious(tmp_path):
    d = tmp_path / "precious"
    (d / "sub").mkdir(parents=True)
    (d / "thesis.tex").write_text("\\chapter{years of work}")
    (d / "sub" / "data.csv").write_text("t,x\n0,1\n")
    return d


def _snapshot(d):
    return {p.relative_to(d).as_posix(): p.read_bytes() for p in d.rglob("*") if p.is_file()}


def _write(target, files, **kw):
    with staged_output_dir(target, **kw) as stage:
        for rel, text in files.items():
            (stage.path / rel).parent.mkdir(parents=True, exist_ok=True)
            (stage.path / rel).write_text(text)
    return stage.result


def test_a_users_folder_is_refused_and_survives(tmp_path):
    d = _precious(tmp_path)
    before = _snapshot(d)
    with pytest.raises(InputError, match=r"--out '.*precious'.*not empty.*thesis\.tex.*new or empty directory"):
        _write(d, {"report.html": "x"})
    assert _snapshot(d) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["precious"], "no temporary directory left"


def test_the_current_directory_is_refused_when_not_empty(tmp_path, monkeypatch):
    (tmp_path / "notes.txt").write_text("mine")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(InputError, match=r"--out '\.'.*not empty.*notes\.txt"):
        check_output_dir(".")
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_an_empty_current_directory_may_be_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = _write(".", {"a.txt": "1"})
    assert res.written == ("a.txt",) and (tmp_path / "a.txt").read_text() == "1"
    assert sorted(p.name for p in tmp_path.iterdir()) == [MARKER_NAME, "a.txt"]


def test_a_regular_file_is_refused_and_unchanged(tmp_path):
    f = tmp_path / "afile"
    f.write_text("keep me")
    with pytest.raises(InputError, match=r"'.*afile': is an existing file, not a directory"):
        _write(f, {"report.html": "x"})
    assert f.read_text() == "keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"], "no hidden .afile.old-* or temporary left"


def test_a_path_under_a_regular_file_is_refused(tmp_path):
    f = tmp_path / "afile"
    f.write_text("keep me")
    with pytest.raises(InputError, match=r"'.*afile' is a regular file, not a directory"):
        _write(f / "sub" / "out", {"a": "1"})
    with pytest.raises(InputError, match=r"'.*afile' is a regular file"):
        check_output_file(f / "x.csv")
    assert f.read_text() == "keep me"


def test_replacing_a_previous_output_removes_only_listed_files(tmp_path):
    d = tmp_path / "rep"
    _write(d, {"report.html": "v1", "figures/a/f1.svg": "1", "figures/b/f2.svg": "2"})
    (d / "my-notes.txt").write_text("added by the user")
    (d / "figures" / "a" / "mine.svg").write_text("a figure of mine")
    res = _write(d, {"report.html": "v2", "figures/b/f2.svg": "2b"})
    assert (d / "report.html").read_text() == "v2" and (d / "figures/b/f2.svg").read_text() == "2b"
    assert not (d / "figures/a/f1.svg").exists(), "a file of the previous output, no longer produced"
    assert res.removed == ("figures/a/f1.svg",)
    assert (d / "my-notes.txt").read_text() == "added by the user"
    assert (d / "figures/a/mine.svg").read_text() == "a figure of mine"
    assert res.kept == ("figures/a/mine.svg", "my-notes.txt")
    assert "kept 2 file(s)" in res.summary()
    manifest = json.loads((d / MARKER_NAME).read_text())
    assert sorted(manifest["files"]) == ["figures/b/f2.svg", "report.html"] and "pending" not in manifest


def test_a_file_the_user_changed_is_neither_overwritten_nor_removed(tmp_path):
    d = tmp_path / "rep"
    _write(d, {"report.html": "v1", "old.svg": "1"})
    (d / "report.html").write_text("edited by hand")
    with pytest.raises(InputError, match=r"report\.html' exists and was not written by labsuite \(or was changed"):
        _write(d, {"report.html": "v2"})
    assert (d / "report.html").read_text() == "edited by hand"
    (d / "report.html").write_text("v1")
    (d / "old.svg").write_text("changed")
    res = _write(d, {"report.html": "v2"})
    assert (d / "old.svg").read_text() == "changed" and res.kept == ("old.svg",) and res.removed == ()


def test_a_users_file_where_labsuite_writes_is_refused(tmp_path):
    d = tmp_path / "rep"
    _write(d, {"report.html": "v1"})
    (d / "results.json").write_text("the user's")
    with pytest.raises(InputError, match=r"results\.json' exists and was not written by labsuite"):
        _write(d, {"report.html": "v2", "results.json": "{}"})
    assert (d / "results.json").read_text() == "the user's" and (d / "report.html").read_text() == "v1"


def test_a_failure_while_writing_leaves_the_target_untouched(tmp_path):
    d = tmp_path / "rep"
    _write(d, {"report.html": "v1"})
    before = _snapshot(d)
    with pytest.raises(RuntimeError, match="render failed"), staged_output_dir(d) as stage:
        (stage.path / "report.html").write_text("half")
        raise RuntimeError("render failed")
    assert _snapshot(d) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]


def test_a_crash_between_renames_leaves_a_recognised_output(tmp_path, monkeypatch):
    # The marker is written before the first rename with both the old and the new hash of every file,
    # so a run killed mid-way leaves a directory the next run may replace.
    d = tmp_path / "rep"
    _write(d, {"a.txt": "old-a", "b.txt": "old-b"})
    real_replace = os.replace
    calls = []

    def flaky(src, dst):
        calls.append(dst)
        if len(calls) == 3:  # the marker written, the first file moved, the second not
            raise KeyboardInterrupt
        return real_replace(src, dst)

    monkeypatch.setattr(outputs.os, "replace", flaky)
    with pytest.raises(KeyboardInterrupt):
        _write(d, {"a.txt": "new-a", "b.txt": "new-b"})
    monkeypatch.setattr(outputs.os, "replace", real_replace)
    assert (d / "a.txt").read_text() == "new-a" and (d / "b.txt").read_text() == "old-b"
    res = _write(d, {"a.txt": "v3"})
    assert res.removed == ("b.txt",) and res.kept == ()


@pytest.mark.parametrize("err", [errno.EROFS, errno.EACCES])
def test_an_unwritable_location_is_an_input_error(tmp_path, monkeypatch, err):
    # Root bypasses permission bits and a read-only mount needs privileges: the OSError the kernel gives
    # (EROFS, EACCES) is injected where the directory is created.
    def refuse(*args, **kwargs):
        raise OSError(err, os.strerror(err), str(tmp_path / "ro"))

    monkeypatch.setattr(outputs.tempfile, "mkdtemp", refuse)
    with pytest.raises(InputError, match=r"--out '.*ro/rep': cannot write there: .*choose"):
        _write(tmp_path / "ro" / "rep", {"a": "1"})
    monkeypatch.setattr(outputs.Path, "mkdir", refuse)
    with pytest.raises(InputError, match=r"cannot write there"):
        claim_output_dir(tmp_path / "ro" / "x")
    with pytest.raises(InputError, match=r"--out '.*run\.csv': cannot write there"):
        write_output_file(tmp_path / "ro" / "run.csv", lambda p: p.write_text("x"))


def test_single_files_are_replaced_only_when_labsuite_wrote_them(tmp_path):
    f = tmp_path / "run.csv"
    f.write_text("the user's data")
    with pytest.raises(InputError, match=r"run\.csv': the file exists already and was not written by labsuite"):
        write_output_file(f, lambda p: p.write_text("new"), is_ours=lambda p: p.read_text().startswith("#"))
    assert f.read_text() == "the user's data"
    f.write_text("# labsuite")
    write_output_file(f, lambda p: p.write_text("# new"), is_ours=lambda p: p.read_text().startswith("#"))
    assert f.read_text() == "# new"
    with pytest.raises(InputError, match="is a directory"):
        write_output_file(tmp_path, lambda p: p.write_text("x"))
    with pytest.raises(InputError, match=r"the directory '.*nonexistent' does not exist"):
        write_output_file(tmp_path / "nonexistent" / "x.toml", lambda p: p.write_text("x"), option="--to",
                          create_parents=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.csv"]


def test_named_files_in_a_shared_directory(tmp_path):
    d = tmp_path / "results"
    d.mkdir()
    (d / "grader.log").write_text("log of the shell script")
    prepare_output_files(d, ["results.json"])
    (d / "results.json").write_text("{}")
    record_output_files(d, ["results.json"])
    prepare_output_files(d, ["results.json"])  # labsuite's own: may be written again
    (d / "results.json").write_text('{"edited": true}')
    with pytest.raises(InputError, match=r"results\.json' exists and was not written by labsuite"):
        prepare_output_files(d, ["results.json"])
    assert (d / "grader.log").read_text() == "log of the shell script"


def test_stale_temporary_directories_of_dead_runs_are_removed(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    pid = int(dead.stdout)
    stale = tmp_path / f".rep{outputs.TEMP_TAG}{pid}-abc"
    (stale / "figures").mkdir(parents=True)
    live = tmp_path / f".rep{outputs.TEMP_TAG}{os.getpid()}-xyz"
    live.mkdir()
    users = tmp_path / ".rep.tmp-123-abc"  # not labsuite's naming: never touched
    users.mkdir()
    assert clean_stale_temp_dirs(tmp_path) == [stale]
    assert live.exists() and users.exists() and not stale.exists()


_RO_SNIPPET = """
import sys
from labsuite.errors import InputError
from labsuite.outputs import staged_output_dir, write_output_file
for attempt in (lambda: staged_output_dir(sys.argv[1] + "/rep").__enter__(),
                lambda: write_output_file(sys.argv[1] + "/run.csv", lambda p: p.write_text("x"))):
    try:
        attempt()
    except InputError as exc:
        print("InputError:", exc)
"""


def test_a_read_only_location_is_an_input_error(tmp_path):
    # The kernel's own refusal, not a mock: a directory without write permission (EACCES) for a normal
    # user; as root (who bypasses permission bits) a read-only tmpfs mounted in a private mount namespace
    # (EROFS). Skipped, saying why, only when neither is possible.
    import shutil

    ro = tmp_path / "ro"
    ro.mkdir()
    if os.geteuid() != 0:
        ro.chmod(0o555)
        try:
            with pytest.raises(InputError, match=r"cannot write there: Permission denied.*choose a directory you"):
                _write(ro / "rep", {"a": "1"})
            with pytest.raises(InputError, match=r"cannot write there: Permission denied"):
                write_output_file(ro / "run.csv", lambda p: p.write_text("x"))
        finally:
            ro.chmod(0o755)
        return
    if shutil.which("unshare") is None:
        pytest.skip("running as root without unshare (util-linux): cannot make a read-only location")
    script = (f'mount -t tmpfs -o ro tmpfs "{ro}" || exit 77; '
              f'exec "{sys.executable}" -c \'{_RO_SNIPPET}\' "{ro}"')
    proc = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True, timeout=60)
    if proc.returncode == 77 or "Operation not permitted" in proc.stderr:
        pytest.skip(f"running as root, cannot mount a read-only tmpfs here: {proc.stderr.strip()[:200]}")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == 2 and all("Read-only file system" in ln and "choose a writable location" in ln
                                   for ln in lines), proc.stdout


def test_staging_inside_the_target_when_its_parent_is_not_writable(tmp_path, monkeypatch):
    # `--out .` in a directory whose parent is read-only (a home directory): the files are staged inside
    # the target itself (same file system), and nothing of it remains.
    target = tmp_path / "out"
    target.mkdir()
    real_access = os.access
    monkeypatch.setattr(outputs.os, "access",
                        lambda p, mode: False if str(p) == str(tmp_path) else real_access(p, mode))
    res = _write(target, {"a.txt": "1", "figures/f.svg": "<svg/>"})
    assert res.written == ("a.txt", "figures/f.svg") and res.kept == ()
    assert sorted(p.name for p in target.iterdir()) == [MARKER_NAME, "a.txt", "figures"]
    # a staging directory a killed run left inside the target neither blocks nor survives the next run
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    stale = target / f".out{outputs.TEMP_TAG}{int(dead.stdout)}-abc"
    stale.mkdir()
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    (fresh / stale.name).mkdir()
    check_output_dir(fresh)  # only labsuite's temporary entry inside: still counts as empty
    _write(target, {"a.txt": "2"})
    assert not stale.exists() and (target / "a.txt").read_text() == "2"


def test_an_older_labsuite_output_is_refused_with_a_hint(tmp_path):
    old = tmp_path / "lab-es"
    old.mkdir()
    (old / "report.html").write_text("<html/>")
    (old / "results.json").write_text(json.dumps({"schema": "labsuite-report/1"}))
    with pytest.raises(InputError, match=r"looks like the output of an older labsuite.*delete it if it is yours"):
        check_output_dir(old)
    with pytest.raises(InputError) as info:
        check_output_dir(_precious(tmp_path))
    assert "older labsuite" not in str(info.value)
