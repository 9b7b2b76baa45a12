"""Figure workers for a report whose PDF is laid out while its figures are drawn.

A cold report spends most of its time in two single-threaded engines: matplotlib (the figures) and WeasyPrint
(the PDF, ~11 s for the whole lab). WeasyPrint needs a figure's *size* to lay the pages out and its *pixels*
only when it writes the PDF, at the very end; and the PDF needs the PNGs only (the SVGs are for the HTML). So
:class:`FigureFarm` forks workers that draw every figure's PNG first, writing each to a hand-off folder as soon
as it is encoded, and keep the matplotlib figure to draw its SVG afterwards, while the PDF child of
:func:`labsuite.report.pdf.start_html_to_pdf` lays the document out on the other core.

* **Work sharing:** a pipe holds one 4-byte ticket (the figure's number) per figure; a worker reads the next
  ticket when it is free, so long and short figures spread over the workers as they come (no thread, no
  shared memory; a read of 4 bytes from a pipe is atomic). When the tickets are gone, each worker draws the
  SVGs of the figures it holds.
* **Hand-off:** ``<n>.png``, ``<n>.svg``, or ``<n>.err`` (the error message) in :attr:`FigureFarm.folder`, each
  written under a temporary name and renamed, so a file that exists is complete. The rendered-figure cache
  (``<digest>.<format>``) is filled the same way.
* **End:** :meth:`FigureFarm.wait` reaps the workers and reads the files; a figure a worker did not finish (it
  died) is an error, and gets an ``.err`` file, so a PDF child waiting for it never waits forever.
* **Priority:** the workers run at a lower priority (:data:`NICE`): the PDF child and the controller FMU
  builds, which the end of the report waits for, get the cores first.
* Workers die with their parent (``PR_SET_PDEATHSIG`` and a watchdog: :func:`labsuite.processes.die_with_parent`).

Linux only (fork); elsewhere :func:`labsuite.report.render.render_figures` draws the figures first.
"""

from __future__ import annotations

import os
import shutil
import signal
import struct
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

from labsuite.experiments.results import FigureSpec

__all__ = ["FigureFarm", "farm_available", "write_atomic"]

#: Bytes of a ticket (the figure's number, little-endian uint32).
_TICKET = 4
#: Most figures one farm takes (all tickets must fit in the pipe's buffer before the workers start).
MAX_FIGURES = 4096
#: Niceness the workers add to their own: the controller FMU builds and the PDF child, on which the report's end
#: waits, get the cores first, and the figures the rest (CFS weights 1024 : 335, about 3 : 1). Measured on the
#: idle 2-core machine, cold report: 19.7 s at 0, 16.4 s at 5, 16.1 s at 10; 5 leaves the figures a fair share
#: when other work runs on the machine.
NICE = 5


def farm_available() -> bool:
    """Whether figures can be drawn by forked workers here (Linux with ``os.fork``)."""
    return sys.platform.startswith("linux") and hasattr(os, "fork")


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` under a temporary name in the same folder (made if missing), then rename it: a
    reader (a waiting PDF child, another report) sees the whole file or none."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(data)
    tmp.replace(path)


class FigureFarm:
    """Forked workers drawing figures: every PNG first, then every SVG (see the module docstring).

    Parameters
    ----------
    jobs : sequence of (int, FigureSpec, mapping)
        Figure number (any distinct non-negative integers), its spec, and where each format goes in the
        rendered-figure cache (``{format: path}``; empty: not cached).
    formats : sequence of {"svg", "png"}
        Formats to draw.
    workers : int
        Processes (at most one per figure).
    nice : int
        Niceness added to the workers (:data:`NICE`; 0: none).
    """

    def __init__(self, jobs: Sequence[tuple[int, FigureSpec, Mapping[str, Path]]], *, formats: Sequence[str],
                 workers: int = 2, nice: int = NICE):
        if not jobs:
            raise ValueError("a figure farm needs at least one figure")
        if len(jobs) > MAX_FIGURES:
            raise ValueError(f"{len(jobs)} figures: a farm takes at most {MAX_FIGURES}")
        bad = [f for f in formats if f not in ("svg", "png")]
        if bad or not formats:
            raise ValueError(f"figure formats {list(formats)!r}: expected 'svg' and/or 'png'")
        self.jobs = {n: (spec, dict(paths)) for n, spec, paths in jobs}
        self.formats = tuple(formats)
        self.folder = Path(tempfile.mkdtemp(prefix="labsuite-figures-"))
        self._pids: list[int] = []
        self._start(max(1, min(workers, len(self.jobs))), nice)

    # -- the workers ------------------------------------------------------------------------------
    def _start(self, workers: int, nice: int) -> None:
        read_fd, write_fd = os.pipe()
        os.write(write_fd, b"".join(struct.pack("<I", n) for n in self.jobs))
        os.close(write_fd)  # the workers see the end of the tickets when they are gone
        parent = os.getpid()
        try:
            for _ in range(workers):
                pid = os.fork()
                if pid == 0:  # pragma: no cover - a worker (its files are tested)
                    code = 1
                    try:
                        code = self._work(read_fd, parent, nice)
                    finally:
                        os._exit(code)
                self._pids.append(pid)
        finally:
            os.close(read_fd)

    def _work(self, tickets: int, parent: int, nice: int) -> int:  # pragma: no cover - runs in a worker
        from labsuite.processes import die_with_parent
        from labsuite.report.figures import draw_png, draw_svg, figure_to_matplotlib

        die_with_parent(parent)
        if nice:
            os.nice(nice)
        held = []
        while len(b := os.read(tickets, _TICKET)) == _TICKET:
            (n,) = struct.unpack("<I", b)
            spec, _ = self.jobs[n]
            try:
                fig = figure_to_matplotlib(spec)
                if "png" in self.formats:
                    self._put(n, "png", draw_png(fig))
                    held.append((n, fig))  # its SVG after every PNG: the PDF waits for the PNGs only
                else:
                    self._put(n, "svg", draw_svg(fig))
            except Exception as exc:  # noqa: BLE001 - reported per figure by the report
                write_atomic(self.folder / f"{n}.err", f"{type(exc).__name__}: {exc}".encode())
        for n, fig in held:
            if "svg" in self.formats:
                try:
                    self._put(n, "svg", draw_svg(fig))
                except Exception as exc:  # noqa: BLE001
                    write_atomic(self.folder / f"{n}.err", f"{type(exc).__name__}: {exc}".encode())
            del fig
        return 0

    def _put(self, n: int, fmt: str, data: bytes) -> None:  # pragma: no cover - runs in a worker
        cached = self.jobs[n][1].get(fmt)
        if cached is not None:
            write_atomic(cached, data)
        write_atomic(self.folder / f"{n}.{fmt}", data)

    # -- the parent -------------------------------------------------------------------------------
    def wait(self) -> dict[int, dict[str, bytes] | str]:
        """Wait for the workers; per figure number, ``{format: bytes}`` or the error message.

        A figure without an error that some format is missing for (its worker died: killed, out of memory)
        gets an error naming the worker's exit status, and an ``.err`` file for a PDF child waiting for it.
        """
        statuses = []
        try:
            for pid in self._pids:
                _, status = os.waitpid(pid, 0)
                statuses.append(os.waitstatus_to_exitcode(status))
        except BaseException:
            self.close()
            raise
        self._pids = []
        out: dict[int, dict[str, bytes] | str] = {}
        for n in self.jobs:
            err = self.folder / f"{n}.err"
            if err.exists():
                out[n] = err.read_text(encoding="utf-8", errors="replace")
                continue
            files = {fmt: self.folder / f"{n}.{fmt}" for fmt in self.formats}
            if all(p.exists() for p in files.values()):
                out[n] = {fmt: p.read_bytes() for fmt, p in files.items()}
            else:
                out[n] = (f"the figure worker ended before drawing it (exit statuses {statuses}; "
                          "negative: killed by that signal)")
                write_atomic(err, out[n].encode())
        return out

    def close(self) -> None:
        """Stop the workers still running, reap them, and remove the hand-off folder."""
        for pid in self._pids:
            try:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
            except (ProcessLookupError, ChildProcessError):
                pass
        self._pids = []
        shutil.rmtree(self.folder, ignore_errors=True)
