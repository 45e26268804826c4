"""The cluster files (``cluster/``): valid as far as this machine can check, and consistent with
the project (its image, token auth, the shared checkout, the paper grid's command)."""

from __future__ import annotations

import copy
import re
from pathlib import Path

import pytest
import yaml

from pipeline.paths import REPO_ROOT

CLUSTER = REPO_ROOT / "cluster"
SHARE = "/mnt/reskill"


def launcher_config() -> dict:
    return yaml.safe_load((CLUSTER / "ray-cluster.yaml").read_text())


def test_the_launcher_config_passes_rays_own_schema_and_a_typo_does_not():
    from ray.autoscaler._private.util import prepare_config, validate_config

    config = launcher_config()
    prepared = prepare_config(copy.deepcopy(config))  # what `ray up` does before validating
    validate_config(prepared)
    assert prepared["max_workers"] == len(config["provider"]["worker_ips"])
    typo = copy.deepcopy(config)
    typo["docker"]["pull_before_rn"] = True
    with pytest.raises(Exception, match="pull_before_rn"):
        validate_config(prepare_config(typo))


def test_the_launcher_runs_the_image_with_token_auth_and_the_share_on_every_node():
    config = launcher_config()
    options = " ".join(config["docker"]["run_options"])
    assert f"-v {SHARE}:{SHARE}" in options
    assert "RAY_AUTH_MODE=token" in options and "RAY_AUTH_TOKEN_PATH=" in options
    head = " ".join(config["head_start_ray_commands"])
    assert "--include-dashboard=false" in head
    assert re.search(rf"RESKILL_RL_STORAGE={SHARE}/\S+ make run SCALE=paper",
                     (CLUSTER / "ray-cluster.yaml").read_text())


def rayjob_documents() -> list[dict]:
    return list(yaml.safe_load_all((CLUSTER / "kuberay-rayjob.yaml").read_text()))


def test_the_rayjob_runs_the_paper_grid_with_token_auth_on_one_shared_volume():
    claim, job = rayjob_documents()
    assert claim["kind"] == "PersistentVolumeClaim"
    assert claim["spec"]["accessModes"] == ["ReadWriteMany"]  # every node writes to the storage
    assert (job["apiVersion"], job["kind"]) == ("ray.io/v1", "RayJob")
    spec = job["spec"]
    assert re.search(rf"RESKILL_RL_STORAGE={SHARE}/\S+ make run SCALE=paper", spec["entrypoint"])
    cluster = spec["rayClusterSpec"]
    assert cluster["authOptions"] == {"mode": "token"}
    pods = [cluster["headGroupSpec"]["template"]] + [g["template"] for g in cluster["workerGroupSpecs"]]
    for pod in pods:
        volumes = {v["name"]: v for v in pod["spec"]["volumes"]}
        (container,) = pod["spec"]["containers"]
        mounts = {m["name"]: m["mountPath"] for m in container["volumeMounts"]}
        assert mounts == {"share": SHARE}
        assert volumes["share"]["persistentVolumeClaim"]["claimName"] == claim["metadata"]["name"]
        assert re.fullmatch(r"(.+/)?reskill:[\w.-]+", container["image"])
        requests, limits = container["resources"]["requests"], container["resources"]["limits"]
        assert requests == limits  # Tune packs trials by the CPUs Ray sees: give them for sure


def test_the_image_the_cluster_files_run_is_the_projects_dockerfile():
    dockerfile = (REPO_ROOT / "Dockerfile").read_text()
    workdir = re.search(r"^WORKDIR (\S+)", dockerfile, re.M).group(1)
    # both files reuse the image's environment for the checkout on the share
    for name in ("ray-cluster.yaml", "kuberay-rayjob.yaml"):
        assert f"{workdir}/.venv" in Path(CLUSTER / name).read_text(), name
