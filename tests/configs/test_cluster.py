"""The cluster files in configs/cluster parse, and the Ray launcher file passes Ray's own validation."""

import re
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]
CLUSTER = ROOT / "configs" / "cluster"


def pinned_ray() -> str:
    match = re.search(r"^ray==(\S+)$", (ROOT / "constraints.txt").read_text(), re.M)
    assert match, "constraints.txt pins ray"
    return match.group(1)


def test_ray_cluster_launcher_config():
    cfg = yaml.safe_load((CLUSTER / "ray-cluster.yaml").read_text())
    assert cfg["provider"]["type"] == "local" and cfg["provider"]["worker_ips"]
    assert any("make setup" in c for c in cfg["setup_commands"])
    assert all(".venv/bin/ray" in c for c in cfg["head_start_ray_commands"] + cfg["worker_start_ray_commands"])
    from ray.autoscaler._private.util import prepare_config, validate_config

    prepared = prepare_config(cfg)          # what `ray up` does first: fill defaults, one node type
    validate_config(prepared)               # Ray's ray-schema.json
    node_type = prepared["available_node_types"][prepared["head_node_type"]]
    assert node_type["max_workers"] == len(cfg["provider"]["worker_ips"])


def test_kuberay_rayjob_manifest():
    job = yaml.safe_load((CLUSTER / "rayjob.yaml").read_text())
    assert (job["apiVersion"], job["kind"]) == ("ray.io/v1", "RayJob")
    spec = job["spec"]
    assert "python -m league.run --config configs/default.yaml" in spec["entrypoint"]
    assert isinstance(yaml.safe_load(spec["runtimeEnvYAML"]), dict)
    cluster = spec["rayClusterSpec"]
    assert cluster["rayVersion"] == pinned_ray()
    head = cluster["headGroupSpec"]["template"]["spec"]["containers"][0]
    workers = cluster["workerGroupSpecs"]
    assert workers and all(w["replicas"] >= 1 for w in workers)
    images = {head["image"], spec["submitterPodTemplate"]["spec"]["containers"][0]["image"]}
    images |= {c["image"] for w in workers for c in w["template"]["spec"]["containers"]}
    assert len(images) == 1                 # one image everywhere (one Ray version)
    assert all(isinstance(v, str) for v in cluster["headGroupSpec"]["rayStartParams"].values())
