"""The robot side installs and runs without the training stack: ``pip install .[deploy]`` pulls no torch, ray
or wandb, and every robot-side module imports and works with those (and the other training-only packages)
made unimportable."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import pytest

pytestmark = pytest.mark.timeout(300)
REPO = Path(__file__).resolve().parents[2]
TRAINING_ONLY = ("torch", "ray", "wandb", "matplotlib", "mcap", "mink", "onnx", "imageio", "imageio_ffmpeg")


def _name(req: str) -> str:
    for sep in "<>=[; ":
        req = req.split(sep)[0]
    return req.lower().replace("_", "-")


def test_deploy_extra_pulls_no_training_stack():
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    robot_side = {_name(r) for r in project["dependencies"] + project["optional-dependencies"]["deploy"]}
    assert {"eclipse-zenoh", "cryptography", "mujoco", "numpy", "safetensors"} <= robot_side
    assert robot_side.isdisjoint({"torch", "ray", "wandb", "matplotlib", "mcap", "mink", "onnx"})
    train = {_name(r) for r in project["optional-dependencies"]["train"]}
    assert {"torch", "ray", "wandb"} <= train


ROBOT_SIDE = """
import importlib.abc, sys
AT_START = set(sys.modules)              # what the interpreter loaded before us (site, .pth hooks)
BLOCKED = set(sys.argv[1].split(","))
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"{name} is not installed on the robot")
sys.meta_path.insert(0, Block())
import numpy as np
import deploy.bundle, deploy.certs, deploy.estop, deploy.match, deploy.reference, deploy.robot, deploy.runner
import deploy.sim, deploy.unitree, deploy.bundle_topic
from deploy.bridge import LocalBridge, LocalBus
from deploy.messages import Channel
from deploy.runner import Runner
from deploy.verify import load_bundle
from deploy.keys import load_public_key
bundle = load_bundle(sys.argv[2], load_public_key(sys.argv[3]), robot="go2")
bus = LocalBus()
runner = Runner("go2", bundle, LocalBridge(bus), state_dir=sys.argv[4])
runner.start()
tx = LocalBridge(bus)
tx.subscribe("go2", Channel.CMD)
tx.send("go2", Channel.OBS, np.zeros(runner.policy.frame_dim), stamp=0.0, episode=1)
assert len(tx.poll("go2", Channel.CMD)) == 1
from deploy.zenoh_config import ZenohOptions, build_config
build_config(ZenohOptions())                      # the real transport's config (imports zenoh)
loaded = sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED)
print("loaded:", loaded)
own = {"deploy", "common", "configs", "swbc", "actors", "league", "learners", "analysis"}
def installed_package(name):
    f = getattr(sys.modules.get(name), "__file__", None) or ""
    return "site-packages" in f or "dist-packages" in f
third = sorted({m.split(".")[0] for m in set(sys.modules) - AT_START} - set(sys.stdlib_module_names) - own)
print("third-party:", ",".join(m for m in third if m.isidentifier() and not m.startswith("_") and installed_package(m)))
sys.exit(1 if loaded else 0)
"""


def _closure(requirements: list[str]) -> set[str]:
    """Installed distributions reachable from ``requirements`` (extras-only requirements skipped)."""
    seen: set[str] = set()
    todo = [_name(r) for r in requirements]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        try:
            reqs = metadata.requires(name) or []
        except metadata.PackageNotFoundError:
            continue
        todo += [_name(r) for r in reqs if "extra ==" not in r]
    return seen


def test_robot_side_runs_with_the_training_stack_blocked(make_bundle, keys, tmp_path):
    """Also: every third-party module the robot side loads comes from a distribution that ``[deploy]``
    installs (directly or as a dependency), so a fresh ``pip install .[deploy]`` has it."""
    proc = subprocess.run([sys.executable, "-c", ROBOT_SIDE, ",".join(TRAINING_ONLY), str(make_bundle()),
                           str(keys.public), str(tmp_path)], cwd=REPO, capture_output=True, text=True, timeout=240,
                          env={**os.environ, "PYTHONPATH": str(REPO)})
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "loaded: []" in proc.stdout
    line = next(x for x in proc.stdout.splitlines() if x.startswith("third-party:"))
    modules = [m.strip() for m in line.split(":", 1)[1].split(",") if m.strip()]
    assert {"numpy", "mujoco", "zenoh", "cryptography"} <= set(modules)
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    installed = _closure(project["dependencies"] + project["optional-dependencies"]["deploy"])
    dists = metadata.packages_distributions()
    missing = {m: dists.get(m) for m in modules if m and not any(_name(d) in installed for d in dists.get(m, []))}
    assert not missing, f"robot-side imports not installed by [deploy]: {missing}"
