"""Submission loading: every malformed archive gets a specific message, never an exception."""

from __future__ import annotations

import json
import os
import stat
import zipfile

import pytest

from labsuite.grading.submission import SubmissionLimits, load_submission

GOOD = b'student_id = "s1"\n[op]\nx0 = [0.0]\n'


def _zip(path, members):
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, data in members.items():
            if isinstance(data, zipfile.ZipInfo):
                zf.writestr(data, b"target")
            else:
                zf.writestr(name, data)
    return path


def test_folder_and_zip_with_top_folder(tmp_path):
    d = tmp_path / "s1"
    d.mkdir()
    (d / "answers.toml").write_bytes(GOOD)
    (d / "controller.py").write_text("class Controller: pass\n")
    (d / "notes.txt").write_text("hi")
    sub = load_submission(d)
    assert sub.answers["op"]["x0"] == [0.0] and sub.controller_name == "controller.py" and not sub.problems
    assert any("notes.txt" in n for n in sub.notes)
    z = _zip(tmp_path / "s1.zip", {"s1/answers.json": json.dumps({"op": {"x0": [1.0]}})})
    assert load_submission(z).answers == {"op": {"x0": [1.0]}}


@pytest.mark.parametrize(("members", "fragment"), [
    ({"../evil.py": b"x", "answers.toml": GOOD}, "path traversal"),
    ({"/abs/answers.toml": GOOD}, "path traversal"),
    ({"answers.toml": b"[op\nx0 = 1"}, "invalid TOML syntax"),
    ({"answers.json": b"{bad json"}, "invalid JSON syntax"),
    ({"answers.toml": GOOD, "answers.json": b"{}"}, "submit exactly one"),
    ({"controller.py": b"x"}, "no answers.toml or answers.json"),
    ({"answers.json": b"[1, 2]"}, "top level must be a table"),
    ({"answers.toml": b"\xff\xfe"}, "not UTF-8"),
])
def test_bad_archives(tmp_path, members, fragment):
    sub = load_submission(_zip(tmp_path / "x.zip", members))
    assert any(fragment in p for p in sub.problems), sub.problems


def test_symlink_in_zip_and_folder(tmp_path):
    info = zipfile.ZipInfo("answers.toml")
    info.external_attr = (stat.S_IFLNK | 0o777) << 16
    sub = load_submission(_zip(tmp_path / "l.zip", {"answers.toml": info}))
    assert any("symbolic link" in p for p in sub.problems) and sub.answers is None
    d = tmp_path / "f"
    d.mkdir()
    os.symlink("/etc/passwd", d / "answers.toml")
    sub = load_submission(d)
    assert any("symbolic link" in p for p in sub.problems) and sub.answers is None


def test_zip_bomb_and_oversized(tmp_path):
    bomb = _zip(tmp_path / "b.zip", {"answers.toml": b"#" + b" " * (50 << 20)})
    sub = load_submission(bomb)
    assert any("compression ratio" in p for p in sub.problems)
    big = tmp_path / "big"
    big.mkdir()
    (big / "answers.toml").write_bytes(b"#" * 2000)
    sub = load_submission(big, limits=SubmissionLimits(max_answers_bytes=1000))
    assert any("larger than the limit of 1000 bytes" in p for p in sub.problems)


def test_not_a_zip_and_missing(tmp_path):
    f = tmp_path / "x.zip"
    f.write_bytes(b"not a zip")
    assert "not a readable zip" in load_submission(f).problems[0]
    assert "does not exist" in load_submission(tmp_path / "nope").problems[0]
    t = tmp_path / "a.tar"
    t.write_bytes(b"")
    assert "folder or a .zip" in load_submission(t).problems[0]
