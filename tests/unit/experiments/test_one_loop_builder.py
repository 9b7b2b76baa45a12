"""Every experiment loop is a loop recipe built by ``labsuite.control.recipe.build_loop_simulation``: the
experiments' own adapter is gone and no experiment module wires blocks by hand."""

from __future__ import annotations

import ast
import importlib.util
from pathlib import Path

import labsuite.experiments as experiments

ROOT = Path(experiments.__file__).resolve().parent


def test_the_experiments_adapter_is_gone():
    assert importlib.util.find_spec("labsuite.experiments.library._cosim_adapter") is None
    assert not (ROOT / "library" / "_cosim_adapter.py").exists()


BLOCKS = {"Simulation", "FMUBlock", "StateFeedback", "IntegralStateFeedback", "KalmanFilter", "DelayedPI",
          "MeasurementNoise", "WhiteNoise", "Quantizer", "Saturation", "FrequencySweep", "Reference", "Sum"}


def test_no_experiment_module_wires_blocks_by_hand():
    """No call of a block or master class, no import from labsuite.cosim or of a block class (parsed, so the
    docstrings may name them)."""
    found = {}
    for path in sorted(ROOT.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        hits = []
        for node in ast.walk(tree):
            if isinstance(node, ast.Call):
                f = node.func
                name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""
                if name in BLOCKS:
                    hits.append(f"{node.lineno}: call {name}(")
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = {a.name for a in node.names}
                if node.module.startswith("labsuite.cosim") or "_cosim_adapter" in node.module or (
                        node.module.startswith("labsuite.control.blocks") and names & BLOCKS):
                    hits.append(f"{node.lineno}: from {node.module} import {', '.join(sorted(names))}")
        if hits:
            found[str(path.relative_to(ROOT))] = hits
    assert not found, found  # build a LoopRecipe and call build_loop_simulation instead
    uses = sorted(p.name for p in ROOT.rglob("*.py") if "build_loop_simulation(" in p.read_text(encoding="utf-8"))
    assert uses == ["_sim.py", "twin_delay.py"], uses
