"""A labsuite run killed with SIGKILL leaves no worker running and no temporary directory behind (for long)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from labsuite.outputs import TEMP_TAG, pid_alive, staged_output_dir

#: Bounded waits (s): a worker notices its parent's death at once (PR_SET_PDEATHSIG) or within the
#: watchdog period (0.5 s); 10 s is generous on a loaded 2-core machine.
WAIT_S = 10.0


def _children(pid: int) -> set[int]:
    out = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.add(int(d.name))
    return out


def _wait_for(predicate, timeout_s: float) -> bool:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if predicate():
            return True
        time.sleep(0.05)
    return predicate()


pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")


def test_killed_parent_takes_its_pool_workers_and_next_run_removes_its_temp_dir(tmp_path):
    script = textwrap.dedent(f"""
        import sys, time
        from labsuite.outputs import staged_output_dir
        from labsuite.processes import process_pool

        pool = process_pool(2)
        futures = [pool.submit(time.sleep, 3600) for _ in range(2)]
        with staged_output_dir({str(tmp_path / "rep")!r}) as stage:
            (stage.path / "report.html").write_bytes(b"x" * 1000)
            print("ready", flush=True)
            time.sleep(3600)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        assert _wait_for(lambda: len(_children(proc.pid)) >= 2, WAIT_S)
        workers = _children(proc.pid)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        proc.stdout.close()
    assert _wait_for(lambda: not any(pid_alive(w) for w in workers), WAIT_S), "orphan pool workers"
    (stale,) = [p for p in tmp_path.iterdir() if TEMP_TAG in p.name]
    assert (stale / "report.html").exists()
    with staged_output_dir(tmp_path / "rep") as stage:  # the next run next to it
        (stage.path / "report.html").write_text("new")
    assert not stale.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]


def test_kill_9_of_labsuite_run_all_leaves_no_orphan_workers(tmp_path):
    env = os.environ | {"LABSUITE_CACHE_DIR": str(tmp_path / "cache")}
    argv = [sys.executable, "-c", "import sys; from labsuite.cli import main; sys.exit(main(sys.argv[1:]))",
            "run", "--all", "--jobs", "2", "--no-cache", "--out", str(tmp_path / "out")]
    proc = subprocess.Popen(argv, env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        started = _wait_for(lambda: len(_children(proc.pid)) >= 2 or proc.poll() is not None, 60.0)
        workers = _children(proc.pid)
        assert started and proc.poll() is None and len(workers) >= 2, "the pool did not start"
        time.sleep(0.5)  # the workers are inside experiments now
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    t0 = time.monotonic()
    assert _wait_for(lambda: not any(pid_alive(w) for w in workers), WAIT_S), "orphan pool workers"
    assert time.monotonic() - t0 < WAIT_S
