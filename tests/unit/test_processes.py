"""labsuite.processes: pool workers end when their parent dies (prctl, and the watchdog fallback)."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from labsuite.outputs import pid_alive

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")


@pytest.mark.parametrize("pdeathsig", [True, False], ids=["prctl", "watchdog-only"])
def test_workers_die_with_their_parent(pdeathsig):
    script = textwrap.dedent(f"""
        import os, time
        import labsuite.processes as lp
        if not {pdeathsig}:
            lp._set_pdeathsig = lambda: False  # the fallback alone (as where prctl is missing)
        pool = lp.process_pool(1)
        print(pool.submit(os.getpid).result(), flush=True)
        pool.submit(time.sleep, 3600)
        time.sleep(3600)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        worker = int(proc.stdout.readline())
        assert pid_alive(worker)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        proc.stdout.close()
    # prctl: at once; the watchdog: within its 0.5 s period. 10 s bounds a loaded 2-core machine.
    t_end = time.monotonic() + 10.0
    while pid_alive(worker) and time.monotonic() < t_end:
        time.sleep(0.05)
    assert not pid_alive(worker), "the worker outlived its parent"
