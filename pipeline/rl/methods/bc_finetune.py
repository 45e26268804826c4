"""``bc_finetune``: behaviour cloning on the task's collection data set, then PPO on the bare task
(the paper's "BC + fine-tuning" baseline: "supervised learning on state-action pairs, then RL
fine-tuning"; the architecture and the fine-tuning algorithm are ours).

The BC policy (``bc@<dataset>``, ``pipeline.bc.train``; params ``bc``) is the mean network of the
flat PPO policy, so fine-tuning starts from it: the PPO module's mean network is loaded with the
BC weights, its log-std is ``rl.bc_finetune.log_std_init`` and its value network starts fresh.
PPO settings: ``rl.bc_finetune`` (as ``rl.ppo``; ``hidden`` must equal ``bc.hidden``). The
trial's fingerprint holds the policy file's hash: a refitted BC policy re-runs this method only.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from pipeline.paths import REPO_ROOT
from pipeline.rl.algorithms.ppo_params import PPOLevelParams
from pipeline.rl.methods.base import register
from pipeline.rl.methods.ppo import FlatPPO, build_flat_ppo_config

BC_ROOT = REPO_ROOT / "models" / "bc"
"""Where ``bc@<dataset>`` writes ``<dataset>/policy.pt``."""


def bc_policy_path(params, task: str) -> Path:
    return BC_ROOT / params.rl.tasks[task].skills / "policy.pt"


BC_POLICY = "bc_policy"
"""``Trial.inputs`` key: the BC policy file's dict (``pipeline.bc.train.load_policy``)."""


def read_bc_policy(params, task: str) -> dict[str, Any]:
    from pipeline.bc.train import load_policy  # torch: only where the policy is read

    path = bc_policy_path(params, task)
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing; run `dvc repro bc@"
                                f"{params.rl.tasks[task].skills}`")
    return load_policy(path)


class BCFinetune(FlatPPO):
    name = "bc_finetune"
    summary = "behaviour cloning on the task's data set, then flat PPO"
    owned_sections = ("bc_finetune",)
    sections = {"bc_finetune": PPOLevelParams(log_std_init=-1.0)}
    # log-std -1 (std 0.37): exploration around the cloned policy rather than from scratch

    def check_params(self, params):
        if list(params.rl.bc_finetune.hidden) == list(params.bc.hidden):
            return []
        return [("rl.bc_finetune.hidden", params.rl.bc_finetune.hidden,
                 f"must equal bc.hidden ({params.bc.hidden}): PPO fine-tunes the BC policy")]

    def build_config(self, trial):
        params, task = trial.params, trial.task
        policy = trial.inputs.get(BC_POLICY) or read_bc_policy(params, task)
        if policy["normalization"] != trial.skills.normalization:
            raise ValueError(f"{bc_policy_path(params, task)} was fitted on inputs normalised "
                             f"otherwise than the task's skill model's; run `dvc repro bc@"
                             f"{params.rl.tasks[task].skills}`")
        return build_flat_ppo_config(trial, params.rl.bc_finetune, self.env_config(trial),
                                     init_policy=policy["state_dict"])

    def trial_inputs(self, params, task: str) -> dict[str, Any]:
        return {BC_POLICY: read_bc_policy(params, task)}

    def required_files(self, params, task: str) -> list[tuple[Path, str]]:
        return [(bc_policy_path(params, task), f"dvc repro bc@{params.rl.tasks[task].skills}")]

    def trial_params(self, params, task: str) -> dict[str, Any]:
        path = bc_policy_path(params, task)
        sha = hashlib.sha256(path.read_bytes()).hexdigest() if path.exists() else None
        return {"bc_finetune": params.rl.bc_finetune.model_dump(mode="json"),
                "bc_policy_sha256": sha}


BC_FINETUNE = register(BCFinetune())
