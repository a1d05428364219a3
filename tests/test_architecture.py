"""The package's layering, read from the source: every import statement (function-level
imports included, since they are dependencies all the same) of every module.

Layers, lowest first: the base (``errors`` and ``_lazy``; ``config``, ``seeding`` and
``robot_params``; ``robot``), ``policy`` (inference), ``estimation``, then ``sim`` and
``compliance`` (peers: neither imports the other, so the deployed controller never
loads the simulator), ``rl``, ``eval``, ``cli``. A module imports only its own part and the
layers below, so no cycle between parts can form; the deploy path (``policy``,
``estimation``, ``compliance``) never imports tqdm or TensorBoard.
"""

from __future__ import annotations

import ast
import subprocess
import sys
import time
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "hybrid_hac"

LAYERS: dict[str, int] = {
    "errors": 0,
    "_lazy": 0,
    "config": 1,
    "seeding": 1,
    "robot_params": 1,
    "robot": 2,
    "policy": 3,
    "estimation": 4,
    "sim": 5,
    "compliance": 5,
    "rl": 6,
    "eval": 7,
    "experiments": 8,
    "cli": 8,
}
"""Top-level part of ``hybrid_hac`` -> its layer."""

DEPLOY_PATH = ("policy", "estimation", "compliance")
TRAINING_ONLY = ("tqdm", "tensorboard", "torch.utils.tensorboard")


def _part(module: str) -> str:
    return module.split(".")[1] if module.count(".") >= 1 else ""


def _imports() -> dict[str, set[str]]:
    """``{module: {imported module, ...}}`` over every ``hybrid_hac`` source file."""
    out: dict[str, set[str]] = {}
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        name = ".".join(rel.parts).removesuffix(".__init__")
        found: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                found.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                found.add(node.module)
                found.update(f"{node.module}.{a.name}" for a in node.names)
        out[name] = found
    return out


IMPORTS = _imports()


def test_every_part_of_the_package_has_a_layer():
    parts = {_part(m) for m in IMPORTS if m != "hybrid_hac"}
    assert parts <= set(LAYERS), f"parts without a layer: {sorted(parts - set(LAYERS))}"


def test_no_module_imports_a_layer_above_its_own_or_a_peer():
    bad = []
    for mod, deps in IMPORTS.items():
        if mod == "hybrid_hac":
            continue
        own = _part(mod)
        for dep in deps:
            if not dep.startswith("hybrid_hac.") or _part(dep) not in LAYERS:
                continue
            other = _part(dep)
            if other == own:
                continue
            if LAYERS[other] >= LAYERS[own]:
                bad.append(f"{mod} imports {dep} ({other}: layer {LAYERS[other]} >= {LAYERS[own]})")
    assert not bad, "\n".join(sorted(bad))


@pytest.mark.parametrize("part", DEPLOY_PATH)
def test_the_deploy_path_imports_no_training_tools(part):
    bad = sorted(
        f"{mod} imports {dep}"
        for mod, deps in IMPORTS.items()
        if _part(mod) == part
        for dep in deps
        if any(dep == t or dep.startswith(t + ".") for t in TRAINING_ONLY)
    )
    assert not bad, "\n".join(bad)


def test_the_deployed_controller_loads_without_training_code_or_the_simulator():
    """Importing the controller and loading the shipped policy pulls in no ``rl``,
    ``eval`` or ``sim`` module, nor TensorBoard (tqdm is left out: torch's own hub
    module imports it)."""
    code = (
        "import sys\n"
        "from hybrid_hac.compliance import HybridController\n"
        "from hybrid_hac.policy.checkpoint import load_low_level, resolve_checkpoint\n"
        "load_low_level(resolve_checkpoint('go1_low'))\n"
        "bad = sorted(m for m in sys.modules if m.startswith(('hybrid_hac.rl', "
        "'hybrid_hac.eval', 'hybrid_hac.sim', 'tensorboard')))\n"
        "print(bad)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_help_answers_in_under_a_second():
    """``hybrid-hac --help`` imports nothing heavy (median of three runs; the budget is
    1 s, the process start included)."""
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        out = subprocess.run(
            [sys.executable, "-m", "hybrid_hac.cli", "--help"], capture_output=True, text=True
        )
        times.append(time.perf_counter() - t0)
        assert out.returncode == 0, out.stderr
        assert "train" in out.stdout and "eval" in out.stdout
    assert sorted(times)[1] < 1.0, times


SHIPPED_LOW = (
    "go1_low",
    "go1_low_v2",
    *(f"go1_low_ablation_{v}" for v in ("full", "no-both", "no-force", "no-vel")),
)
SHIPPED_HIGH = (
    "go1_high_b10",
    "go1_high_b30",
    "go1_high_conditioned",
    "go1_high_b10_v2",
    "go1_high_b30_v2",
    "go1_high_conditioned_v2",
)
RECORDED = Path(__file__).resolve().parent / "data" / "shipped_policy_outputs.npz"


@pytest.mark.parametrize("name", SHIPPED_LOW)
def test_shipped_low_level_gives_its_recorded_outputs(name):
    """Actions and both estimates of the shipped low levels on recorded inputs, as
    recorded before the package's restructuring into policy/compliance/rl (go1_low_v2:
    at its release, on go1_low's inputs; float32, same CPU kernels: equal to 1e-5)."""
    import numpy as np
    import torch

    from hybrid_hac.policy.checkpoint import load_low_level, resolve_checkpoint

    rec = np.load(RECORDED)
    policy, _, _ = load_low_level(resolve_checkpoint(name))
    with torch.no_grad():
        h = torch.from_numpy(rec[f"{name}/history"])
        _, f, v = policy.estimate(h)
        a = policy.act_inference(h)
    np.testing.assert_allclose(a.numpy(), rec[f"{name}/actions"], atol=1e-5)
    np.testing.assert_allclose(f.numpy(), rec[f"{name}/force"], atol=1e-4)
    np.testing.assert_allclose(v.numpy(), rec[f"{name}/velocity"], atol=1e-5)


@pytest.mark.parametrize("name", SHIPPED_HIGH)
def test_shipped_high_level_gives_its_recorded_residuals(name):
    import numpy as np
    import torch

    from hybrid_hac.compliance.residual_policy import load_high_level_policy
    from hybrid_hac.policy.checkpoint import resolve_checkpoint

    rec = np.load(RECORDED)
    net, _ = load_high_level_policy(resolve_checkpoint(name))
    with torch.no_grad():
        r = net(torch.from_numpy(rec[f"{name}/obs"]))
    np.testing.assert_allclose(r.numpy(), rec[f"{name}/residual"], atol=1e-5)


@pytest.mark.parametrize("name", SHIPPED_LOW + SHIPPED_HIGH)
def test_every_shipped_checkpoint_names_its_version_date_and_commit(name):
    """A semantic version, an ISO date and the code version (package + commit) that
    made it; a low level also its deploy block, equal to what its training config
    gives; no work-period words in its text metadata."""
    import re

    from hybrid_hac.policy.checkpoint import (
        deploy_info,
        load_checkpoint,
        resolve_checkpoint,
    )

    ckpt = load_checkpoint(resolve_checkpoint(name))
    rel = ckpt["release"]
    assert re.fullmatch(r"\d+\.\d+\.\d+", rel["version"]), rel
    assert re.fullmatch(r"\d{4}-\d{2}-\d{2}", rel["date"]), rel
    assert re.fullmatch(r"\d+\.\d+\.\d+.*\+[0-9a-f]{7,}", rel["code_version"]), rel
    if ckpt["stage"] == "low":
        derived = deploy_info({"config": ckpt["config"]})
        assert deploy_info(ckpt) == derived
    text = " ".join(str(v) for k, v in ckpt.items() if isinstance(v, str))
    assert not re.search(r"session|#\d", text, re.I), text
