"""IntegralStateFeedback: the law, the integral update after the output, anti-windup, set-point weight, checks,
and the compiled engine against the Python loop on the plant FMU."""

from __future__ import annotations

import numpy as np
import pytest

from labsuite.control.blocks import IntegralStateFeedback
from labsuite.errors import InputError

NAMES = dict(state_names=["a", "b"], state_units=["rad", "rad/s"], output_names=["a"], output_units=["rad"],
             control_names=["u"], control_units=["V"])


def block(**kw):
    args = dict(NAMES, x0=[0.5, 0.0], u0=[1.0], sample_time_s=0.1, limits={"u": (-2.0, 2.0)}) | kw
    return IntegralStateFeedback([[2.0, 1.0]], [[4.0]], **args)


def test_law_and_integral_update_without_saturation():
    b = block(aw_time_s=None)
    b.reset(rng=np.random.default_rng(0), t0_s=0.0)
    # x = x0 + [0.1, 0], y = 0.6: u = 1 - 2 * 0.1 = 0.8, z advances by 0.1 * (0.6 - 0.5) after the output
    out = b.step(0.0, np.array([0.6, 0.0, 0.6]))
    np.testing.assert_allclose(out, [0.8, 0.0], rtol=0, atol=1e-15)
    out = b.step(0.1, np.array([0.6, 0.0, 0.6]))
    np.testing.assert_allclose(out, [0.8 - 4.0 * 0.01, 0.01], rtol=0, atol=1e-15)


def test_anti_windup_keeps_the_integrator_bounded_under_saturation():
    outs = {}
    for aw in (None, 0.2):
        b = block(aw_time_s=aw)
        b.reset(rng=np.random.default_rng(0), t0_s=0.0)
        u = np.array([0.5, 0.0, 0.0])  # y stays 0.5 below the reference: the integral pushes u up
        for k in range(200):
            o = b.step(0.1 * k, u)
        outs[aw] = o
    assert outs[None][0] == pytest.approx(2.0) and outs[0.2][0] == pytest.approx(2.0)  # saturated both ways
    # without anti-windup z integrates -0.5 per second for ever (exact sum of the 199 updates); with it the
    # back-calculation holds the unsaturated command near the limit: z settles where Tt (y - r) = -(v - u) / Ki
    assert outs[None][1] == pytest.approx(-0.5 * 0.1 * 199, rel=1e-12)
    assert abs(outs[0.2][1]) < 0.5


def test_set_point_weight_and_reference_inputs():
    full = block(references=True, ref_weight=1.0, aw_time_s=None)
    none = block(references=True, ref_weight=0.0, aw_time_s=None)
    for b in (full, none):
        b.reset(rng=np.random.default_rng(0), t0_s=0.0)
    x = np.array([0.5, 0.0, 0.5, 0.7])  # at x0, reference stepped from 0.5 to 0.7
    assert full.step(0.0, x)[0] == pytest.approx(1.0 + 2.0 * 0.2)  # the proportional path sees the step
    assert none.step(0.0, x)[0] == pytest.approx(1.0)  # only the integrator will
    assert [s.name for s in full.inputs] == ["a", "b", "y_a", "ref_a"]
    assert "y_a" not in full.feedthrough and "ref_a" in full.feedthrough


def test_bad_arguments_are_all_listed():
    with pytest.raises(InputError) as exc:
        IntegralStateFeedback([[1.0]], [[1.0, 2.0]], **NAMES, x0=[0.0], u0=[0.0], sample_time_s=0.0,
                              aw_time_s=-1.0, ref_weight=2.0)
    msg = str(exc.value)
    for part in ("Kx", "Ki", "x0", "sample_time_s", "aw_time_s", "ref_weight"):
        assert part in msg


def test_compiled_engine_matches_the_python_loop(monkeypatch):
    """The LQG with integrators on the virtual rig (noise, quantization, saturation, reference steps): the
    compiled step loop and the Python loop agree to rounding (C and numpy dot products: rtol 1e-9)."""
    import labsuite.cosim.master as master
    from labsuite.experiments.context import Context
    from labsuite.experiments.library import twin_rig
    from labsuite.experiments.registry import get_spec

    ctx = Context(get_spec("guide-3.3.6-rig-reference").with_params(t_final_s=3.0), workers=1)
    d = twin_rig.rig_design(ctx, v=0.01)
    run = twin_rig.design_run(ctx, d, integral=True, ref_steps=[(1.0, {"phi": 0.3, "theta": 0.2})], ref_weight=0.5)
    orig = master.Simulation.run
    out = {}
    for engine in ("c", "python"):
        monkeypatch.setattr(master.Simulation, "run",
                            lambda self, *, t_final_s, seed=None, engine_=engine, **kw: orig(
                                self, t_final_s=t_final_s, seed=seed, engine=engine_))
        out[engine], = twin_rig.run_on_rig(ctx, [run])
    assert (out["c"].meta["engine"], out["python"].meta["engine"]) == ("c", "python")
    np.testing.assert_allclose(out["c"].u, out["python"].u, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(out["c"].extra["int_phi"], out["python"].extra["int_phi"], rtol=1e-9, atol=1e-12)
