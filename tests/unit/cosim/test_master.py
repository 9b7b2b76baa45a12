"""The master with pure-Python blocks: wiring checks, order within a step, sample-and-hold, faults, results."""

from __future__ import annotations

import numpy as np
import pytest

from labsuite.cosim import Block, Simulation, load_npz, signals
from labsuite.errors import InputError, SimulationError


class Counter(Block):
    """Outputs the number of its own sample hits so far and the time it was called at."""

    def __init__(self, name="cnt", sample_time_s=None):
        self.name, self.sample_time_s = name, sample_time_s
        self.outputs = signals([("n", "1"), ("t", "s")])

    def reset(self, *, rng, t0_s):
        self.n = 0
        return np.array([-1.0, -1.0])

    def step(self, t_s, u):
        self.n += 1
        return np.array([self.n, t_s])


class Gain(Block):
    """y = g * u (direct feedthrough unless told otherwise)."""

    def __init__(self, name, g=2.0, unit="1", feedthrough=None, init=0.0):
        self.name, self.g, self.init = name, g, init
        self.inputs = signals([("u", unit)])
        self.outputs = signals([("y", unit)])
        self.feedthrough = feedthrough

    def reset(self, *, rng, t0_s):
        return np.array([self.init])

    def step(self, t_s, u):
        return self.g * u


class Source(Block):
    """y = f(t)."""

    def __init__(self, name, f, unit="1"):
        self.name, self.f = name, f
        self.outputs = signals([("y", unit)])

    def step(self, t_s, u):
        return np.array([self.f(t_s)])


class Noisy(Block):
    """One draw from its own generator per step."""

    def __init__(self, name="rand"):
        self.name = name
        self.outputs = signals([("w", "1")])

    def reset(self, *, rng, t0_s):
        self.rng = rng

    def step(self, t_s, u):
        return self.rng.standard_normal(1)


def test_time_is_t0_plus_k_dt_exactly():
    sim = Simulation([Counter()], [], dt_s=1e-3, t0_s=0.1)
    r = sim.run(t_final_s=0.1 + 2.0)
    k = np.arange(2001)
    # exact: the master computes t0 + k*dt from the integer k (never an accumulated sum)
    np.testing.assert_array_equal(r.time_s, 0.1 + k * 1e-3)
    np.testing.assert_array_equal(r["cnt.t"], r.time_s)
    assert r.metadata["steps_done"] == 2000


def test_sample_and_hold_at_multiple_of_master_step():
    sim = Simulation([Counter(sample_time_s=0.03)], [], dt_s=0.01)
    r = sim.run(t_final_s=0.1)
    # hits at k = 0, 3, 6, 9 hold their values in between (integer counts: exact comparison)
    np.testing.assert_array_equal(r["cnt.n"], [1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4])
    np.testing.assert_allclose(r["cnt.t"], [0, 0, 0, .03, .03, .03, .06, .06, .06, .09, .09], rtol=0, atol=1e-15)


def test_feedthrough_order_and_one_step_delay_on_non_feedthrough_input():
    # src -> a (feedthrough) -> b (feedthrough): same-step propagation regardless of the order given.
    # c has no feedthrough and reads d, which runs after it: c sees d's value from the previous step.
    blocks = [Gain("b", 3.0), Gain("a", 2.0), Source("src", lambda t: t), Gain("c", 1.0, feedthrough=frozenset(),
                                                                           init=-5.0), Gain("d", 10.0)]
    wires = ["src.y -> a.u", "a.y -> b.u", "b.y -> d.u", "d.y -> c.u"]
    sim = Simulation(blocks, wires, dt_s=0.5)
    r = sim.run(t_final_s=2.0)
    t = r.time_s
    np.testing.assert_allclose(r["b.y"], 6 * t, rtol=0, atol=1e-14)  # same step through a then b
    assert sim.order == ["src", "a", "b", "c", "d"]  # ties keep the given order: c runs before d
    # c (no feedthrough) reads d, which runs after it: d's value from the previous step (d's init 0)
    np.testing.assert_allclose(r["c.y"], np.concatenate([[0.0], 60 * t[:-1]]), rtol=0, atol=1e-13)


def test_estimator_sees_previous_control_in_a_loop():
    # plant-free loop "est" (no feedthrough) -> "ctl" (feedthrough) -> "est": no algebraic loop;
    # est outputs its last input (a unit delay), ctl = est + 1: ctl_k = ctl_{k-1} + 1 with ctl_{-1} = init.
    class Delay(Block):
        name = "est"
        inputs = signals([("u", "V")])
        outputs = signals([("y", "V")])
        feedthrough = frozenset()

        def reset(self, *, rng, t0_s):
            self.prev = 0.0
            return np.array([0.0])

        def step(self, t_s, u):
            out = np.array([u[0]])  # u is the control held from the previous step
            return out

    class Ctl(Block):
        name = "ctl"
        inputs = signals([("x", "V")])
        outputs = signals([("u", "V")])

        def reset(self, *, rng, t0_s):
            return np.array([10.0])

        def step(self, t_s, u):
            return u + 1.0

    sim = Simulation([Ctl(), Delay()], ["ctl.u -> est.u", "est.y -> ctl.x"], dt_s=1.0)
    r = sim.run(t_final_s=4.0)
    assert sim.order == ["est", "ctl"]
    # est_k = ctl_{k-1} (ctl_{-1} = 10 from reset), ctl_k = est_k + 1 (exact small integers)
    np.testing.assert_array_equal(r["est.y"], [10, 11, 12, 13, 14])
    np.testing.assert_array_equal(r["ctl.u"], [11, 12, 13, 14, 15])


def test_wiring_problems_are_all_listed_with_suggestions():
    blocks = [Gain("amp", unit="V"), Gain("amp2", unit="rad"), Source("src", lambda t: 1.0, unit="V"),
              Counter("cnt", sample_time_s=0.015)]
    wires = ["src.y -> amp.u", "src.yy -> amp2.u", "srk.y -> amp.u", "src.y -> amp2.u", "src.y -> amp.u",
             "not a wire"]
    with pytest.raises(InputError) as info:
        Simulation(blocks, wires, dt_s=0.01)
    text = str(info.value)
    assert "has no output 'yy' (did you mean 'y'?)" in text
    assert "unknown block 'srk' (did you mean 'src'?)" in text
    assert "unit mismatch" in text and "[V]" in text and "[rad]" in text
    assert "already driven by 'src.y'" in text
    assert "expected 'block.signal -> block.signal'" in text
    assert "sample_time_s = 0.015 is not an integer multiple" in text
    assert "input 'amp2.u' [rad] is not connected" in text
    assert len(info.value.problems) >= 7


def test_algebraic_loop_is_reported_with_its_wires():
    with pytest.raises(InputError, match="algebraic loop.*a.y -> b.u.*b.y -> a.u|algebraic loop.*b.y -> a.u"):
        Simulation([Gain("a"), Gain("b")], ["a.y -> b.u", "b.y -> a.u"], dt_s=0.1)
    # the same loop with one non-feedthrough input is fine
    Simulation([Gain("a"), Gain("b", feedthrough=frozenset())], ["a.y -> b.u", "b.y -> a.u"], dt_s=0.1)


def test_t_final_must_be_a_whole_number_of_steps():
    sim = Simulation([Counter()], [], dt_s=0.01)
    with pytest.raises(InputError, match="must be a positive integer"):
        sim.run(t_final_s=0.015)
    with pytest.raises(InputError, match="seed"):
        sim.run(t_final_s=0.02, seed=-1)


def test_non_finite_value_stops_with_time_block_signal_and_partial_result():
    sim = Simulation([Source("src", lambda t: 1.0 / (0.5 - t) if t < 0.5 else np.nan), Gain("g")],
                     ["src.y -> g.u"], dt_s=0.1)
    with pytest.raises(SimulationError) as info:
        sim.run(t_final_s=1.0)
    err = info.value
    assert err.block == "src" and err.signal == "y"
    assert err.time_s == pytest.approx(0.5, abs=1e-12)  # t = 5 * 0.1 up to rounding
    assert "t = 0.5 s" in str(err) and "'src'" in str(err)
    part = err.partial
    assert part.status == "failed" and len(part.time_s) == 6  # samples 0..5, the last one non-finite
    assert np.isnan(part["src.y"][-1]) and np.all(np.isfinite(part["src.y"][:-1]))


def test_exception_in_a_user_block_names_the_block():
    def boom(t):
        if t > 0.25:
            raise RuntimeError("sensor unplugged")
        return t

    sim = Simulation([Source("sensor", boom)], [], dt_s=0.1)
    with pytest.raises(SimulationError, match="block 'sensor' raised RuntimeError at t = 0.3 s.*unplugged") as info:
        sim.run(t_final_s=1.0)
    assert info.value.block == "sensor"
    assert len(info.value.partial.time_s) == 3


def test_divergence_is_reported_as_unstable_not_a_crash():
    sim = Simulation([Source("ramp", lambda t: np.exp(t), unit="rad")], [], dt_s=0.01,
                     divergence_bounds={"ramp.y": 100.0})
    r = sim.run(t_final_s=10.0)
    assert r.status == "unstable" and not r.ok
    t_cross = np.log(100.0)  # exp(t) > 100 first at the sample after ln(100) = 4.605 s
    assert r.message.startswith("unstable at t = 4.61 s: ramp.y = ")
    assert r.time_s[-1] == pytest.approx(np.ceil(t_cross / 0.01) * 0.01, abs=1e-9)
    with pytest.raises(InputError, match="did you mean 'ramp.y'"):
        Simulation([Source("ramp", np.exp)], [], dt_s=0.01, divergence_bounds={"ramp.yy": 1.0})


def test_seeds_reproducible_and_independent_per_block():
    sim = Simulation([Noisy("a"), Noisy("b")], [], dt_s=0.1)
    r1, r2, r3 = (sim.run(t_final_s=5.0, seed=s) for s in (7, 7, 8))
    np.testing.assert_array_equal(r1["a.w"], r2["a.w"])  # same seed: bit-identical
    assert not np.allclose(r1["a.w"], r3["a.w"])  # other seed: other noise
    assert not np.allclose(r1["a.w"], r1["b.w"])  # each block has its own stream
    assert r1.metadata["seed"] == 7


def test_result_csv_and_npz_round_trip(tmp_path):
    sim = Simulation([Source("src", np.sin, unit="rad"), Gain("g", unit="rad")], ["src.y -> g.u"], dt_s=0.1)
    r = sim.run(t_final_s=1.0, seed=3)
    assert r.unit("g.y") == "rad"
    with pytest.raises(InputError, match="did you mean 'g.y'"):
        r["g.yy"]
    back = load_npz(r.to_npz(tmp_path / "r.npz"))
    np.testing.assert_array_equal(back["g.y"], r["g.y"])  # binary round trip: exact
    assert back.metadata["seed"] == 3 and back.units["src.y"] == "rad"
    lines = r.to_csv(tmp_path / "r.csv").read_text().splitlines()
    assert lines[0].startswith("# {") and lines[1] == "time [s],src.y [rad],g.y [rad]"
    row = [float(v) for v in lines[3].split(",")]
    np.testing.assert_allclose(row, [0.1, np.sin(0.1), 2 * np.sin(0.1)], rtol=1e-15, atol=0)  # repr round trip


def test_appending_a_block_keeps_the_other_blocks_noise():
    # SeedSequence(seed).spawn in the order the discrete blocks are given: child i is the same whatever
    # comes after it (the documented guarantee), so the first two streams are bit-identical
    two = Simulation([Noisy("a"), Noisy("b")], [], dt_s=0.1).run(t_final_s=2.0, seed=5)
    three = Simulation([Noisy("a"), Noisy("b"), Noisy("c")], [], dt_s=0.1).run(t_final_s=2.0, seed=5)
    np.testing.assert_array_equal(two["a.w"], three["a.w"])
    np.testing.assert_array_equal(two["b.w"], three["b.w"])
    # each block's stream is the spawned child's, independently recomputed here
    child = np.random.SeedSequence(5).spawn(3)[2]
    np.testing.assert_array_equal(three["c.w"], np.random.default_rng(child).standard_normal(21))
