"""The fixed-step co-simulation master.

Wiring is by name, ``"plant.phi -> kalman.y_phi"``, and is checked before anything runs: unknown
blocks or signals (with the nearest name suggested), inputs wired twice, unwired block inputs,
unit mismatches, sample times that are not integer multiples of the master step, and
direct-feedthrough algebraic loops. Every problem is listed in one
:class:`~labsuite.errors.InputError`.

Order within a master step ``k`` (time ``t_k = t0_s + k * dt_s``, computed from the integer ``k``):

1. The continuous blocks' (FMUs') outputs at ``t_k`` are on the bus (read after initialization,
   then after each advance).
2. The discrete blocks run in a topological order of their direct-feedthrough dependencies (so
   measurements -> noise/quantizer -> estimator -> controller -> saturation); ties keep the order
   in which the blocks were given. A block runs only at its sample hits (``k`` a multiple of
   ``sample_time_s / dt_s``) and holds its outputs in between (sample-and-hold). A non-feedthrough
   input wired from a block later in the order sees that block's value from step ``k - 1`` (the
   estimator's ``u`` is the control applied over ``[t_{k-1}, t_k)``).
3. All signals at ``t_k`` are recorded. Every :data:`DIVERGENCE_CHECK_STEPS` steps (and at the end)
   the new rows are checked in one vectorized pass: the first row with a non-finite value stops the
   run with a :class:`~labsuite.errors.SimulationError` naming its time, block and signal (the most
   upstream block in the execution order), keeping the partial result up to that row; a value beyond
   its divergence bound ends the run as ``status = "unstable"`` with the message
   ``"unstable at t = ... s: ..."``, the result cut at the first offending sample. If an FMU or a
   block fails in between, a non-finite value recorded before the failure is reported as its cause.
4. The continuous blocks get their wired inputs (held over ``[t_k, t_{k+1})``) and advance by ``dt_s``.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from labsuite.cosim.block import Block, ContinuousBlock, kinds_compatible, units_compatible
from labsuite.cosim.result import SimResult
from labsuite.errors import InputError, SimulationError, suggest

__all__ = ["Connection", "Simulation", "parse_connection", "DIVERGENCE_CHECK_STEPS", "DEFAULT_DIVERGENCE_BOUND"]

#: Steps between two checks (non-finite values and divergence bounds) of the recorded rows.
DIVERGENCE_CHECK_STEPS = 50
#: Default bound on |signal| (in the signal's unit) beyond which the run is declared unstable.
DEFAULT_DIVERGENCE_BOUND = 1e6


@dataclass(frozen=True)
class Connection:
    """One wire ``src_block.src_signal -> dst_block.dst_signal``."""

    src_block: str
    src_signal: str
    dst_block: str
    dst_signal: str

    def __str__(self) -> str:
        return f"{self.src_block}.{self.src_signal} -> {self.dst_block}.{self.dst_signal}"


def parse_connection(item: str | tuple[str, str] | Connection) -> Connection:
    """Parse ``"a.x -> b.u"`` or ``("a.x", "b.u")`` into a :class:`Connection`.

    Raises
    ------
    InputError
        When the text is not of the form ``block.signal -> block.signal``.
    """
    if isinstance(item, Connection):
        return item
    if isinstance(item, str):
        parts = [p.strip() for p in item.split("->")]
    else:
        parts = [str(p).strip() for p in item]
    if len(parts) != 2 or any("." not in p for p in parts):
        raise InputError(f"connection {item!r}: expected 'block.signal -> block.signal'")
    (sb, _, ss), (db, _, ds) = (p.partition(".") for p in parts)
    if not (sb and ss and db and ds):
        raise InputError(f"connection {item!r}: expected 'block.signal -> block.signal'")
    return Connection(sb, ss, db, ds)


class Simulation:
    """A closed loop of FMUs and Python blocks on a fixed master step.

    Parameters
    ----------
    blocks : sequence
        :class:`~labsuite.cosim.block.Block` (discrete) and
        :class:`~labsuite.cosim.block.ContinuousBlock` (e.g. :class:`~labsuite.cosim.FMUBlock`) objects.
    connections : iterable of str or (str, str)
        Wires ``"src.signal -> dst.signal"``.
    dt_s : float
        Master step in s.
    t0_s : float
        Start time in s.
    divergence_bound : float
        Default bound on ``|signal|`` for the instability verdict (signal units).
    divergence_bounds : mapping of str to float, optional
        Per-signal bounds by ``"block.signal"`` (e.g. ``{"plant.phi": 1.5}`` rad).

    Raises
    ------
    InputError
        Listing every wiring, unit, sample-time and algebraic-loop problem.
    """

    def __init__(self, blocks: Sequence[Block | ContinuousBlock], connections: Iterable, *, dt_s: float,
                 t0_s: float = 0.0, divergence_bound: float = DEFAULT_DIVERGENCE_BOUND,
                 divergence_bounds: Mapping[str, float] | None = None,
                 metadata: Mapping[str, Any] | None = None):
        problems: list[str] = []
        #: Extra metadata copied into every result (e.g. ``{"recipe": {...}}``, the loop recipe it came from).
        self.metadata = dict(metadata or {})
        try:
            self.dt_s = float(dt_s)
            self.t0_s = float(t0_s)
        except (TypeError, ValueError):
            raise InputError(f"dt_s = {dt_s!r}, t0_s = {t0_s!r}: expected numbers in s") from None
        if not (math.isfinite(self.dt_s) and self.dt_s > 0):
            problems.append(f"dt_s = {dt_s!r}: expected a finite master step > 0 s")
        if not math.isfinite(self.t0_s):
            problems.append(f"t0_s = {t0_s!r}: expected a finite start time in s")
        if not divergence_bound > 0:
            problems.append(f"divergence_bound = {divergence_bound!r}: expected > 0")
        self.divergence_bound = float(divergence_bound)
        self.blocks: dict[str, Any] = {}
        for blk in blocks:
            name = getattr(blk, "name", None)
            if not isinstance(name, str) or not name or "." in name or "->" in name:
                problems.append(f"block {blk!r}: name {name!r} must be a non-empty string without '.'")
                continue
            if name in self.blocks:
                problems.append(f"block name '{name}' is used twice")
                continue
            self.blocks[name] = blk
            for group in ("inputs", "outputs"):
                names = [s.name for s in getattr(blk, group)]
                dup = sorted({n for n in names if names.count(n) > 1})
                if dup:
                    problems.append(f"block '{name}': duplicate {group[:-1]} names {dup}")
        self.continuous = [b for b in self.blocks.values() if isinstance(b, ContinuousBlock)]
        self.discrete = [b for b in self.blocks.values() if not isinstance(b, ContinuousBlock)]
        self._ratio: dict[str, int] = {}
        for b in self.discrete:
            ts = getattr(b, "sample_time_s", None)
            if ts is None:
                self._ratio[b.name] = 1
                continue
            r = float(ts) / self.dt_s if self.dt_s > 0 else float("nan")
            if not (math.isfinite(r) and r >= 1 - 1e-9 and abs(r - round(r)) <= 1e-9 * max(1.0, r)):
                problems.append(f"block '{b.name}': sample_time_s = {ts!r} is not an integer multiple of the "
                                f"master step dt_s = {self.dt_s!r} (ratio {r:.6g})")
            else:
                self._ratio[b.name] = int(round(r))
        self.connections: list[Connection] = []
        for item in connections:
            try:
                self.connections.append(parse_connection(item))
            except InputError as exc:
                problems += exc.problems
        self._src: dict[tuple[str, str], tuple[str, str]] = {}
        for c in self.connections:
            problems += self._check_connection(c)
        for b in self.discrete:
            for s in b.inputs:
                if (b.name, s.name) not in self._src:
                    problems.append(f"input '{b.name}.{s.name}' [{s.unit}] is not connected")
        self.divergence_bounds: dict[str, float] = {}
        all_outputs = [f"{b.name}.{s.name}" for b in self.blocks.values() for s in b.outputs]
        for key, val in (divergence_bounds or {}).items():
            if key not in all_outputs:
                problems.append(f"divergence_bounds: signal '{key}' is unknown{suggest(key, all_outputs)}")
            elif not val > 0:
                problems.append(f"divergence_bounds['{key}'] = {val!r}: expected > 0")
            else:
                self.divergence_bounds[key] = float(val)
        if not problems:
            problems += self._order()
        if problems:
            raise InputError(problems)

    # -- checks --------------------------------------------------------------------------
    def _check_connection(self, c: Connection) -> list[str]:
        out = []
        src, dst = self.blocks.get(c.src_block), self.blocks.get(c.dst_block)
        if src is None:
            out.append(f"connection '{c}': unknown block '{c.src_block}'{suggest(c.src_block, self.blocks)}")
        if dst is None:
            out.append(f"connection '{c}': unknown block '{c.dst_block}'{suggest(c.dst_block, self.blocks)}")
        if out:
            return out
        so = {s.name: s for s in src.outputs}
        di = {s.name: s for s in dst.inputs}
        if c.src_signal not in so:
            out.append(f"connection '{c}': block '{c.src_block}' has no output '{c.src_signal}'"
                       f"{suggest(c.src_signal, so)}; outputs: {', '.join(so) or '(none)'}")
        if c.dst_signal not in di:
            out.append(f"connection '{c}': block '{c.dst_block}' has no input '{c.dst_signal}'"
                       f"{suggest(c.dst_signal, di)}; inputs: {', '.join(di) or '(none)'}")
        if out:
            return out
        key = (c.dst_block, c.dst_signal)
        if key in self._src:
            prev = self._src[key]
            out.append(f"connection '{c}': input '{c.dst_block}.{c.dst_signal}' is already driven by "
                       f"'{prev[0]}.{prev[1]}'")
            return out
        su, du = so[c.src_signal].unit, di[c.dst_signal].unit
        sk, dk = getattr(so[c.src_signal], "kind", "real"), getattr(di[c.dst_signal], "kind", "real")
        if not kinds_compatible(sk, dk):
            out.append(f"connection '{c}': type mismatch, output '{c.src_block}.{c.src_signal}' is {sk} but input "
                       f"'{c.dst_block}.{c.dst_signal}' is {dk} (a {sk} value cannot drive a {dk} input without "
                       "rounding; give the source block an output of kind '" + dk + "')")
            return out
        if not units_compatible(su, du):
            out.append(f"connection '{c}': unit mismatch, output '{c.src_block}.{c.src_signal}' is in [{su}] "
                       f"but input '{c.dst_block}.{c.dst_signal}' expects [{du}]")
            return out
        self._src[key] = (c.src_block, c.src_signal)
        return out

    def _order(self) -> list[str]:
        """Topological order of the discrete blocks along direct-feedthrough edges (Kahn)."""
        names = [b.name for b in self.discrete]
        deps: dict[str, dict[str, str]] = {n: {} for n in names}
        for (db, ds), (sb, ss) in self._src.items():
            if db not in deps or sb not in deps:
                continue
            ft = getattr(self.blocks[db], "feedthrough", None)
            if ft is None or ds in ft:
                deps[db].setdefault(sb, f"{sb}.{ss} -> {db}.{ds}")
        order: list[str] = []
        remaining = list(names)
        while remaining:
            ready = [n for n in remaining if all(d in order for d in deps[n])]
            if not ready:
                cyc = self._find_cycle(remaining, deps)
                return ["algebraic loop through direct-feedthrough inputs: " + "; ".join(cyc)
                        + " (break it with a block whose input has no direct feedthrough, e.g. a delay)"]
            order.append(ready[0])
            remaining.remove(ready[0])
        self.order = order
        return []

    @staticmethod
    def _find_cycle(remaining: list[str], deps: dict[str, dict[str, str]]) -> list[str]:
        start = remaining[0]
        path, seen = [start], {start: 0}
        node = start
        while True:
            nxt = next(d for d in deps[node] if d in remaining)
            if nxt in seen:
                cyc = path[seen[nxt]:] + [nxt]
                return [deps[cyc[i + 1]][cyc[i]] if cyc[i] in deps[cyc[i + 1]] else "?" for i in range(len(cyc) - 1)]
            seen[nxt] = len(path)
            path.append(nxt)
            node = nxt

    # -- run -----------------------------------------------------------------------------
    def run(self, *, t_final_s: float, seed: int | None = None, engine: str = "auto") -> SimResult:
        """Run from ``t0_s`` to ``t_final_s``.

        Parameters
        ----------
        t_final_s : float
            Final time in s; ``(t_final_s - t0_s) / dt_s`` must be an integer (within 1e-9).
        seed : int, optional
            Seed of the run; each discrete block gets its own generator spawned from it (in the
            order the discrete blocks were given), so appending a block after the others does not
            change their noise (inserting one earlier shifts the streams of the blocks after it).
            ``None`` draws fresh entropy (recorded in the metadata).
        engine : {"auto", "python", "c"}
            ``"c"``: the compiled step loop (:mod:`labsuite.cosim.cengine`; every block must have
            a compiled form and every FMU must be co-simulation); ``"python"``: the generated
            Python loop; ``"auto"`` (default): ``"c"`` when possible. The engine used is recorded
            in the metadata.

        Returns
        -------
        SimResult
            ``status`` is ``"ok"`` or ``"unstable"``.

        Raises
        ------
        InputError
            Bad ``t_final_s`` or seed.
        SimulationError
            FMU error, exception in a block or non-finite value; ``.partial`` holds the result up to
            the failing time, ``.time_s``, ``.block`` and ``.signal`` locate it.
        """
        span = (float(t_final_s) - self.t0_s) / self.dt_s
        n = int(round(span))
        if not (math.isfinite(span) and n >= 1 and abs(span - n) <= 1e-9 * max(1.0, span)):
            raise InputError(f"t_final_s = {t_final_s!r}: (t_final_s - t0_s) / dt_s = {span:.9g} must be a "
                             f"positive integer (t0_s = {self.t0_s}, dt_s = {self.dt_s})")
        if engine not in ("auto", "python", "c"):
            raise InputError(f"engine = {engine!r}: expected 'auto', 'python' or 'c'")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0):
            raise InputError(f"seed = {seed!r}: expected a non-negative integer")
        ss = np.random.SeedSequence(None if seed is None else int(seed))
        children = ss.spawn(len(self.discrete))
        rngs = {b.name: np.random.default_rng(c) for b, c in zip(self.discrete, children, strict=True)}

        layout: list[tuple[str, str, str, str]] = []  # (block, signal, unit, description)
        slices: dict[str, tuple[int, int]] = {}
        bus_order = [b.name for b in self.continuous] + self._bus_layout()
        for name in bus_order:
            blk = self.blocks[name]
            a = len(layout)
            layout += [(name, s.name, s.unit, s.description) for s in blk.outputs]
            slices[name] = (a, len(layout))
        index = {(b, s): i for i, (b, s, _, _) in enumerate(layout)}
        self._layout_cur = layout
        nbus = len(layout)
        bus = np.zeros(nbus)
        rec = np.empty((n + 1, nbus))
        bounds = np.full(nbus, self.divergence_bound)
        for i, (b, s, _u, _d) in enumerate(layout):  # counters, modes, flags: no default bound
            if getattr(self._signal(b, s), "kind", "real") != "real":
                bounds[i] = np.inf
        for key, val in self.divergence_bounds.items():
            b, _, s = key.partition(".")
            bounds[index[(b, s)]] = val

        def src_index(blk) -> np.ndarray:
            return np.array([index[self._src[(blk.name, s.name)]] for s in blk.inputs
                             if (blk.name, s.name) in self._src], dtype=np.intp)

        def entry(name):
            blk = self.blocks[name]
            a, b = slices[name]
            idx, view, r = src_index(blk), bus[a:b], self._ratio[name]
            make = getattr(blk, "kernel", None)
            if make is not None:  # optional fast path: the block reads u and writes into the bus in place
                n_in = idx.size
                contiguous = n_in > 0 and bool(np.all(np.diff(idx) == 1))
                ubuf = bus[idx[0]:idx[0] + n_in] if contiguous else np.zeros(n_in)
                kern = make(ubuf, view)
                if kern is not None:
                    return (kern, None if (contiguous or n_in == 0) else idx, ubuf, view, r, name, True)
            return (blk.step, idx, None, view, r, name, False)

        plan: list[tuple] = []
        cplan = []
        meta_blocks: dict[str, Any] = {}
        self._engine_used = "python"
        state = {"k": 0, "phase": "initialization"}
        t_final = self.t0_s + n * self.dt_s
        opened: list[ContinuousBlock] = []
        wall0 = _time.perf_counter()
        try:
            try:
                for blk in self.continuous:
                    wired = sorted((s.name for s in blk.inputs if (blk.name, s.name) in self._src),
                                   key=lambda nm, b=blk: index[self._src[(b.name, nm)]])  # bus order
                    state["block"] = blk.name
                    blk.open(t0_s=self.t0_s, t_final_s=t_final, wired_inputs=wired)
                    opened.append(blk)
                    a, b = slices[blk.name]
                    idx = np.array([index[self._src[(blk.name, nm)]] for nm in wired], dtype=np.intp)
                    # With several continuous blocks every one gets a private input buffer, gathered from the bus
                    # for all of them before any advances (Jacobi coupling: each sees the others' outputs at t_k).
                    contiguous = (idx.size > 0 and bool(np.all(np.diff(idx) == 1))
                                  and len(self.continuous) == 1)
                    ubuf = bus[idx[0]:idx[0] + idx.size] if contiguous else np.zeros(idx.size)
                    blk.bind(ubuf, bus[a:b])
                    blk.read_outputs(self.t0_s)
                    cplan.append((blk.advance, None if contiguous else idx, ubuf, blk.name))
                for blk in self.discrete:
                    state["block"] = blk.name
                    init = blk.reset(rng=rngs[blk.name], t0_s=self.t0_s)
                    if init is not None:
                        a, b = slices[blk.name]
                        bus[a:b] = init
                plan = [entry(name) for name in self.order]
                prog = None
                if engine in ("auto", "c"):
                    prog, why = self._compiled_program(plan, cplan, n, bus)
                    if prog is None and engine == "c":
                        raise InputError(f"engine='c' is not possible: {why}")
                self._engine_used = "c" if prog is not None else "python"
                k = self._loop(n, bus, rec, bounds, plan, cplan, state, prog)
                if k == -2:  # an FMU requested the end of the simulation (normal termination)
                    k_last, term = self._finish_terminated(n, bus, rec, bounds, plan, cplan, state, prog)
                    if term is None:  # a signal beyond its bound before the end: unstable
                        k = -1
            except SimulationError as exc:
                rows = state.get("rows", 0)
                exc.partial = self._result(rec[:rows], layout, rows, n, seed, ss, meta_blocks, "failed", str(exc),
                                           wall0)
                raise
            except InputError:
                raise
            except Exception as exc:
                k, rows, where = state["k"], state.get("rows", 0), state.get("block", "?")
                t = self.t0_s + k * self.dt_s
                partial = self._result(rec[:rows], layout, rows, n, seed, ss, meta_blocks, "failed", str(exc), wall0)
                raise SimulationError(f"block '{where}' raised {type(exc).__name__} at t = {t:.6g} s "
                                      f"({state['phase']}): {exc}", time_s=t, block=where,
                                      partial=partial) from exc
        finally:
            for blk in opened:
                blk.close()
        if k == -1:  # unstable
            krow, col = state["unstable"]
            t = self.t0_s + krow * self.dt_s
            b, s, unit, _ = layout[col]
            msg = (f"unstable at t = {t:.6g} s: {b}.{s} = {rec[krow, col]:.6g} {unit} exceeds the divergence "
                   f"bound {bounds[col]:.6g} {unit}")
            return self._result(rec[:krow + 1], layout, krow, n, seed, ss, meta_blocks, "unstable", msg, wall0)
        if k == -2:
            t_term = term["time_s"]
            msg = (f"terminated by FMU '{term['block']}' at t = {t_term:.6g} s: {term['reason']}"
                   + ("" if term["complete"] else f" (the result ends at the last communication point, "
                                                   f"t = {self.t0_s + k_last * self.dt_s:.6g} s)"))
            res = self._result(rec[:k_last + 1], layout, k_last, n, seed, ss, meta_blocks, "ok", msg, wall0)
            res.metadata["terminated"] = dict(term)
            return res
        return self._result(rec, layout, n, n, seed, ss, meta_blocks, "ok", "", wall0)

    def _finish_terminated(self, n, bus, rec, bounds, plan, cplan, state, prog):
        """After an FMU asked to stop during the advance of step ``k``: the last row and the termination.

        When every terminating FMU reached ``t_{k+1}`` the discrete blocks run at ``k + 1`` and that
        row is recorded (the run ends there); otherwise the result ends at ``t_k``. Returns the last
        row index and the termination record (the earliest, if several FMUs asked).
        """
        k = state["k"]
        terms = [b.termination for b in self.continuous if getattr(b, "termination", None) is not None]
        term = min(terms, key=lambda d: d["time_s"])
        last = k
        if all(d["complete"] for d in terms) and k + 1 <= n:
            if prog is not None:
                from labsuite.cosim import cengine

                dops, nd, cops, nc, _keep, _cd = prog
                cengine.run_chunk(dops, nd, cops, nc, bus, rec, k + 1, k + 2, k + 1, self.t0_s, self.dt_s)
            else:
                run, _names = self._compile(plan, cplan)
                run(k + 1, self.t0_s, self.dt_s, bus, rec, state, lambda a, b: False, k + 1)
            last = k + 1
        seg = rec[:last + 1]
        bad = ~(np.abs(seg) <= bounds)
        if bad.any():
            row = int(np.nonzero(bad.any(axis=1))[0][0])
            if not np.all(np.isfinite(seg[row])):
                state["rows_fixed"] = row + 1
                self._raise_nonfinite(seg[row], self.t0_s + row * self.dt_s)
            state["unstable"] = (row, int(np.nonzero(bad[row])[0][0]))
            return row, None
        return last, term

    def _signal(self, block: str, name: str):
        return next(s for s in self.blocks[block].outputs if s.name == name)

    def _bus_layout(self) -> list[str]:
        """Order of the discrete blocks' outputs on the bus (not the execution order).

        Chosen so that as many consumers as possible find their inputs contiguous on the bus and
        can read them as a view (no gather per step): a discrete block needs its sources in its
        input order, an FMU only as a contiguous set (its wired inputs are sorted by bus position).
        All layouts are tried for up to 6 discrete blocks; otherwise the execution order is used.
        """
        import itertools

        names = list(self.order)
        if len(names) > 6 or not names:
            return names
        widths = {n: len(self.blocks[n].outputs) for n in names}
        offset0 = sum(len(b.outputs) for b in self.continuous)
        cont_pos = {}
        pos = 0
        for b in self.continuous:
            for s in b.outputs:
                cont_pos[(b.name, s.name)] = pos
                pos += 1
        consumers = []
        for blk in self.blocks.values():
            srcs = [self._src[(blk.name, s.name)] for s in blk.inputs if (blk.name, s.name) in self._src]
            if srcs:
                consumers.append((isinstance(blk, ContinuousBlock), srcs))
        out_index = {n: {s.name: i for i, s in enumerate(self.blocks[n].outputs)} for n in names}

        def score(perm) -> int:
            start, off = {}, offset0
            for n in perm:
                start[n] = off
                off += widths[n]
            total = 0
            for unordered, srcs in consumers:
                idx = [cont_pos[s] if s in cont_pos else start[s[0]] + out_index[s[0]][s[1]] for s in srcs]
                if unordered:
                    idx = sorted(idx)
                total += all(b - a == 1 for a, b in zip(idx, idx[1:], strict=False))
            return total

        best, best_score = names, score(names)
        for perm in itertools.permutations(names):
            sc = score(perm)
            if sc > best_score:
                best, best_score = list(perm), sc
        return best

    def _loop(self, n, bus, rec, bounds, plan, cplan, state, prog=None) -> int:
        """The hot loop; returns ``n`` when complete, ``-1`` when a divergence bound was exceeded.

        The loop is generated as Python source specialized to this simulation (blocks unrolled, no
        per-step tuple unpacking or branching on block kinds), then executed. On an exception
        ``state`` records the step ``k``, the block, and how many rows are complete.
        """
        t0, dt = self.t0_s, self.dt_s

        def check_rows(first: int, last: int) -> bool:
            """Rows first..last: non-finite -> SimulationError, beyond a bound -> unstable (True)."""
            seg = rec[first:last + 1]
            bad = ~(np.abs(seg) <= bounds)  # NaN compares False: caught here too
            if not bad.any():
                return False
            row = int(np.nonzero(bad.any(axis=1))[0][0])
            if not np.all(np.isfinite(seg[row])):
                state["rows_fixed"] = first + row + 1
                self._raise_nonfinite(seg[row], t0 + (first + row) * dt)
            state["unstable"] = (first + row, int(np.nonzero(bad[row])[0][0]))
            return True

        state["phase"] = "step"
        try:
            if prog is not None:
                return self._run_compiled(prog, n, bus, rec, state, check_rows)
            run, names = self._compile(plan, cplan)
            return run(n, t0, dt, bus, rec, state, check_rows)
        except BaseException as exc:
            k, cur = state.get("k", 0), state.get("cur", 0)
            if "block_fixed" in state:
                state["block"] = state["block_fixed"]
            else:
                state["block"] = names[cur]
            rows = state.get("rows_fixed", k if cur < len(plan) else k + 1)
            state["rows"] = rows
            if "rows_fixed" not in state and isinstance(exc, Exception):
                # a non-finite value recorded before the failure is its root cause: blame it instead
                finite = np.isfinite(rec[:rows]).all(axis=1)
                if not finite.all():
                    row = int(np.nonzero(~finite)[0][0])
                    state["rows"] = row + 1
                    try:
                        self._raise_nonfinite(rec[row], t0 + row * dt)
                    except SimulationError as err:
                        raise err from exc
            raise

    def _run_compiled(self, prog, n, bus, rec, state, check_rows) -> int:
        """The compiled engine, in chunks of DIVERGENCE_CHECK_STEPS steps (checks in between).

        FMUs waiting in initialization mode: step 0's discrete blocks run alone (``n = 0``), the
        FMUs get those inputs and leave initialization, row 0 is re-recorded, then step 0's advance
        runs without the discrete ops. Returns ``n``, ``-1`` (unstable) or ``-2`` (an FMU asked to stop).
        """
        from labsuite.cosim import cengine

        dops, nd, cops, nc, _keep, cdicts = prog
        step = DIVERGENCE_CHECK_STEPS
        pending = [b for b in self.continuous if getattr(b, "_pending_init", False)]
        k_start = 0
        if pending:
            cengine.run_chunk(dops, nd, cops, nc, bus, rec, 0, 1, 0, self.t0_s, self.dt_s)
            state.update(k=0, cur=len(self.order))
            for g in cdicts:  # the inputs at t0 (the engine gathers private buffers only before advancing)
                if g["kind"] == "gather":
                    g["c"][:] = bus[g["vr_in"]]
            for b in pending:
                state["block_fixed"] = b.name
                b.finish_initialization()
            state.pop("block_fixed", None)
            rc, k_fail, status = cengine.run_chunk(dops, 0, cops, nc, bus, rec, 0, 1, n, self.t0_s, self.dt_s)
            if rc:
                r = self._compiled_failure(prog, rc, k_fail, status, rec, state)
                if r is not None:
                    return r
            k_start = 1
        for k0 in range(k_start, n + 1, step):
            k1 = min(k0 + step, n + 1)
            rc, k_fail, status = cengine.run_chunk(dops, nd, cops, nc, bus, rec, k0, k1, n, self.t0_s, self.dt_s)
            if rc:
                r = self._compiled_failure(prog, rc, k_fail, status, rec, state)
                if check_rows(0 if k0 == 1 else k0, k_fail):
                    state["k"] = k_fail
                    return -1
                return r
            state["k"] = k1 - 1
            if check_rows(0 if k0 == 1 else k0, k1 - 1):
                state["k"] = k1 - 1
                return -1
        state["k"] = n
        return n

    def _compiled_failure(self, prog, rc, k_fail, status, rec, state) -> int:
        """A failing FMU op of the compiled engine: a requested termination (returns -2) or the error."""
        dops, nd, cops, nc, _keep, cdicts = prog
        op = cdicts[rc - 1]
        blk = self.blocks[op["block"]]
        state.update(k=k_fail, rows_fixed=k_fail + 1, block_fixed=op["block"])
        t = self.t0_s + k_fail * self.dt_s
        which, st = divmod(status, 10)
        if hasattr(blk, "c_terminated") and blk.c_terminated(st, which, cops[rc - 1].s, t, self.dt_s):
            for later in cdicts[rc:]:  # the FMUs after it in the plan have not advanced yet (Jacobi: same inputs)
                if later["kind"] != "gather" and later["block"] != op["block"]:
                    self.blocks[later["block"]].advance(t, self.dt_s)
            state.pop("rows_fixed")
            state.pop("block_fixed")
            return -2
        finite = np.isfinite(rec[:k_fail + 1]).all(axis=1)
        if not finite.all():  # a non-finite value recorded before is the cause
            row = int(np.nonzero(~finite)[0][0])
            state["rows_fixed"] = row + 1
            self._raise_nonfinite(rec[row], self.t0_s + row * self.dt_s)
        blk._check(max(st, 2), op["names"][which - 1], t)
        return -2  # pragma: no cover - _check raised

    def _compiled_program(self, plan, cplan, n, bus):
        """The plan as compiled-engine ops, or ``(None, reason)`` when a block has no compiled form."""
        from labsuite.cosim import cengine

        for _fn, _idx, _ubuf, _view, _r, name, _fast in plan:
            blk = self.blocks[name]
            if not hasattr(blk, "c_ops") or not getattr(blk, "c_compatible", True):
                return None, f"block '{name}' ({type(blk).__name__}) has no compiled form"
        for _adv, _idx, _ubuf, name in cplan:
            blk = self.blocks[name]
            if not hasattr(blk, "c_ops") or not getattr(blk, "c_compatible", True):
                return None, f"block '{name}' ({type(blk).__name__}) has no compiled form"
        if not cengine.available():
            return None, cengine._error or "compiled engine unavailable"
        dops: list[dict] = []
        for _fn, idx, ubuf, view, r, name, fast in plan:
            if not fast:  # no Python kernel: make the input buffer here (a bus view when contiguous)
                n_in = idx.size
                if n_in == 0:
                    ubuf, idx = np.zeros(0), None
                elif bool(np.all(np.diff(idx) == 1)):
                    ubuf, idx = bus[idx[0]:idx[0] + n_in], None
                else:
                    ubuf = np.zeros(n_in)
            hits = n // r + 1
            ops = self.blocks[name].c_ops(ubuf, view, hits,
                                          hit_times_s=self.t0_s + (np.arange(hits) * r) * self.dt_s)
            if ops is None:
                return None, f"block '{name}' has no compiled form"
            if idx is not None:
                ops = [{"kind": "gather", "n": idx.size, "c": ubuf, "vr_in": idx}] + list(ops)
            for o in ops:
                o["period"] = r
            dops += ops
        gathers: list[dict] = []
        advances: list[dict] = []
        for _adv, idx, ubuf, name in cplan:  # all inputs sampled before any continuous block advances (Jacobi)
            ops = self.blocks[name].c_ops()
            if ops is None:
                return None, f"block '{name}' has no compiled form"
            if idx is not None:
                gathers.append({"kind": "gather", "n": idx.size, "c": ubuf, "vr_in": idx, "block": name})
            for o in ops:
                o["block"] = name
            advances += ops
        cdicts: list[dict] = gathers + advances
        keep: list = []
        return (cengine.build_ops(dops, keep), len(dops), cengine.build_ops(cdicts, keep), len(cdicts), keep,
                cdicts), ""

    def _compile(self, plan, cplan):
        """Generate the specialized step loop (see :meth:`_loop`)."""
        blocks = [self.blocks[name] for (_a, _i, _u, name) in cplan]
        env: dict[str, Any] = {"CHECK": DIVERGENCE_CHECK_STEPS}
        ind = " " * 12
        body: list[str] = []
        names: list[str] = []
        for j, (fn, idx, ubuf, view, r, name, fast) in enumerate(plan):
            env.update({f"f{j}": fn, f"i{j}": idx, f"u{j}": ubuf, f"v{j}": view})
            names.append(name)
            if fast:
                stmts = ([f"take(i{j}, out=u{j})"] if idx is not None else []) + [f"f{j}(t)"]
            else:
                stmts = [f"v{j}[:] = f{j}(t, take(i{j}))"]
            body.append(f"cur = {j}")
            if r == 1:
                body += stmts
            else:
                body.append(f"if k % {int(r)} == 0:")
                body += ["    " + x for x in stmts]
        D = len(plan)
        names.append("(record)")
        fin = [blk for (_a, _i, _u, _n), blk in zip(cplan, blocks or [None] * len(cplan), strict=True)
               if blk is not None and getattr(blk, "_pending_init", False)]
        if fin:  # FMUs waiting in initialization mode get the inputs computed at t0, then leave it
            def finish(bus):
                for _adv, idx, ubuf, _name in cplan:  # the inputs at t0 (private buffers are gathered later)
                    if idx is not None:
                        bus.take(idx, out=ubuf)
                for j, blk in enumerate(blocks):
                    if getattr(blk, "_pending_init", False):
                        blk.finish_initialization()
                    env[f"a{j}"] = blk.advance

            env["FIN"] = finish
            body += [f"cur = {D + 1}", "if k == 0:", "    FIN(bus)"]
        body += [f"cur = {D}", "rec[k] = bus",
                 "if k - last >= CHECK or k == n:", "    if check_rows(last, k):", "        state['k'] = k",
                 "        return -1", "    last = k + 1", "if k == n:", "    break"]
        for j, (adv, idx, ubuf, name) in enumerate(cplan):  # sample every continuous block's inputs first ...
            env.update({f"a{j}": adv, f"ci{j}": idx, f"cu{j}": ubuf})
            names.append(name)
            if idx is not None:
                body += [f"cur = {D + 1 + j}", f"take(ci{j}, out=cu{j})"]
        for j in range(len(cplan)):  # ... then advance them all (Jacobi)
            body += [f"cur = {D + 1 + j}", f"a{j}(t, dt)"]
        term = [j for j, blk in enumerate(blocks or []) if hasattr(blk, "termination")]
        if term:  # an FMU that asked to stop ends the run after this step (normal termination)
            env.update({f"T{j}": blocks[j] for j in term})
            body += ["if " + " or ".join(f"T{j}.termination is not None" for j in term) + ":",
                     "    state['k'] = k", "    return -2"]
        src = "\n".join([
            "def run(n, t0, dt, bus, rec, state, check_rows, k0=0):",
            "    take = bus.take",
            "    k = cur = 0",
            "    last = k0",
            "    try:",
            "        for k in range(k0, n + 1):",
            "            t = t0 + k * dt",
            *[ind + line for line in body],
            "    except BaseException:",
            "        state['k'] = k",
            "        state['cur'] = cur",
            "        raise",
            "    state['k'] = n",
            "    return n",
        ])
        exec(compile(src, "<labsuite.cosim step loop>", "exec"), env)  # noqa: S102 - generated from the plan
        return env["run"], names

    def _raise_nonfinite(self, bus, t):
        bad = np.nonzero(~np.isfinite(bus))[0]
        if bad.size == 0:  # finite but the sum overflowed: leave it to the divergence check
            return
        # blame the most upstream block: FMUs first, then the execution order
        rank = {b.name: i for i, b in enumerate(self.continuous)}
        rank.update({n: len(rank) + i for i, n in enumerate(self.order)})
        col = min(bad, key=lambda c: (rank[self._layout_cur[c][0]], c))
        b, s = self._layout_cur[col][:2]
        raise SimulationError(f"non-finite value at t = {t:.6g} s: block '{b}' output '{s}' = {bus[col]}",
                              time_s=t, block=b, signal=s)

    def _result(self, rows, layout, k, n, seed, ss, meta_blocks, status, message, wall0) -> SimResult:
        import fmpy
        import scipy

        import labsuite

        m = rows.shape[0]
        time_s = self.t0_s + np.arange(m) * self.dt_s
        signals: dict[str, np.ndarray] = {}
        units: dict[str, str] = {}
        descr: dict[str, str] = {}
        for i, (b, s, unit, d) in enumerate(layout):
            key = f"{b}.{s}"
            signals[key] = rows[:, i].copy()
            units[key] = unit
            descr[key] = d
        index = {(b, s): i for i, (b, s, _, _) in enumerate(layout)}
        for blk in self.continuous:  # inputs applied to the FMUs (held over [t_k, t_k+1))
            for s in blk.inputs:
                src = self._src.get((blk.name, s.name))
                if src is not None:
                    key = f"{blk.name}.{s.name}"
                    signals[key] = rows[:, index[src]].copy()
                    units[key] = s.unit
                    descr[key] = f"input applied to {blk.name} (from {src[0]}.{src[1]})"
        wall = _time.perf_counter() - wall0
        blocks_meta = {}
        for name, blk in self.blocks.items():
            try:
                params = blk.parameters()
            except Exception as exc:  # noqa: BLE001 - metadata must not hide the run's outcome
                params = {"error": str(exc)}
            blocks_meta[name] = {"type": type(blk).__name__, "sample_time_s": getattr(blk, "sample_time_s", None),
                                 "parameters": params}
        meta = {
            "seed": seed, "entropy": int(ss.entropy) if seed is None else None,
            "t0_s": self.t0_s, "dt_s": self.dt_s, "steps_planned": n, "steps_done": max(0, m - 1),
            "t_final_s": self.t0_s + n * self.dt_s, "order": list(self.order),
            "connections": [str(c) for c in self.connections],
            "divergence_bound": self.divergence_bound, "divergence_bounds": dict(self.divergence_bounds),
            "blocks": blocks_meta,
            "fmu_sha256": {b.name: getattr(b, "sha256", None) for b in self.continuous},
            "descriptions": descr,
            "wall_time_s": wall, "us_per_step": 1e6 * wall / max(1, m - 1),
            "engine": getattr(self, "_engine_used", "python"),
            "versions": {"labsuite": labsuite.__version__, "fmpy": fmpy.__version__, "numpy": np.__version__,
                         "scipy": scipy.__version__},
        }
        meta.update(self.metadata)
        return SimResult(time_s, signals, units, meta, status, message)
