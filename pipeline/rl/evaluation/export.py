"""A trained policy as files that load without running code: tensors and a JSON description.

One folder per trial, written when the trial finishes (``pipeline.rl.sweep.run``) and published by
the RL stage as ``models/rl/<task>/<method>/seed-<n>/`` (a DVC output of ``rl@<task>``):

- ``<module id>.pt``: the ``state_dict`` of each trained module (for ReSkill ``high`` and
  ``residual``, for a flat method ``default_policy``), saved with ``torch.save``: plain tensors,
  so ``torch.load(path, weights_only=True)`` reads them and a downloaded policy cannot execute
  anything on load (RLlib's own checkpoints pickle classes).
- ``policy.json``: what rebuilding the modules needs: the format version, task, method, seed,
  whether the modules are RLlib's inference-only variants (what the env runners act with: SAC's
  has no Q networks),
  the task steps trained, the residual gate at the end, the skill model the trial used (its path
  and SHA-256: the modules are rebuilt around it, and a different file is refused) and the
  trial's effective params.

A policy depends on the params of its trial's fingerprint (``POLICY_SECTIONS``); the sweep keeps a
finished trial when only the other sections change (the data, skill training, exploration, the
report), so its recorded copy of those may be of an older schema. ``load_policy`` takes each of
them as recorded where it is still valid and at its default where it is not; a recorded policy
section that does not validate is refused by name.

``load_policy`` rebuilds the modules from the method's own RLlib config (the same
``Method.build_config`` the trial trained with, so the networks match the state dicts exactly)
without building an algorithm: no learners, no env runners.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from pipeline.config import ParamsFile, params_model
from pipeline.data.shards import sha256_file
from pipeline.paths import REPO_ROOT
from pipeline.rl.methods import get_method
from pipeline.rl.trial import SkillModelBlob, Trial
from pipeline.sections import Section

FORMAT_VERSION = 1
POLICY_FILE = "policy.json"
POLICY_SECTIONS = ("run", "envs", "rl")
"""The params sections a trial's fingerprint covers (``pipeline.rl.sweep.run``): what shapes a
policy."""


class PolicyFileError(ValueError):
    """An exported policy folder that is missing, of another format, or inconsistent."""


def export_policy(folder: Path, modules: dict[str, Any], description: dict[str, Any]) -> Path:
    """Write ``modules``' weights and ``description`` (task, method, seed, env_steps,
    residual_weight, skill_model, skill_model_sha256, params) to ``folder``, replacing it whole
    (written beside, then renamed: a kill leaves the old folder or the new one)."""
    import torch

    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{folder.name}-", dir=folder.parent))
    files = {}
    for module_id, module in sorted(modules.items()):
        files[module_id] = f"{module_id}.pt"
        state = {key: value.detach().cpu().clone() for key, value in module.state_dict().items()}
        torch.save(state, staging / files[module_id])
    # what the sampling side holds (SAC's env runner drops its Q networks): rebuilt the same way
    inference_only = {bool(getattr(module, "inference_only", False)) for module in modules.values()}
    if len(inference_only) > 1:
        raise ValueError("export_policy: modules mix inference-only and full ones")
    content = {"format_version": FORMAT_VERSION, **description, "modules": files,
               "inference_only": inference_only.pop()}
    (staging / POLICY_FILE).write_text(json.dumps(content, indent=2, sort_keys=True))
    if folder.exists():
        shutil.rmtree(folder)
    staging.rename(folder)
    return folder


def read_description(folder: Path) -> dict[str, Any]:
    path = Path(folder) / POLICY_FILE
    if not path.is_file():
        raise PolicyFileError(f"{path}: no exported policy here (the RL stage writes one per "
                              "finished trial: `dvc repro rl@<task>`)")
    try:
        description = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise PolicyFileError(f"{path}: not valid JSON ({err})") from None
    version = description.get("format_version")
    if version != FORMAT_VERSION:
        raise PolicyFileError(f"{path}: format_version {version!r}; this code reads "
                              f"{FORMAT_VERSION} (re-export it with `dvc repro rl@<task>`)")
    return description


@dataclass
class LoadedPolicy:
    """An exported policy, ready for ``pipeline.rl.evaluation.evaluate``."""

    method: Any  # pipeline.rl.methods.base.Method
    params: Any  # pipeline.config.Params, the trial's own
    task: str
    seed: int
    env_steps: float
    residual_weight: float
    skills: Any  # pipeline.rl.trial.SkillModelBlob, the task's skill model
    modules: dict[str, Any]

    def env_config(self, episode_seed: int) -> dict[str, Any]:
        return self.method.env_config(Trial(self.params, self.task, episode_seed, self.skills))


def recorded_params(recorded: dict[str, Any], source: Path) -> ParamsFile:
    """The params a policy recorded, as this version reads them: ``POLICY_SECTIONS`` as recorded
    (refused when they do not validate), every other section as recorded where it validates,
    else at its default (see the module's docstring)."""
    model = params_model()
    kept = dict(recorded)
    for name, field in model.model_fields.items():
        section = field.annotation
        if name in POLICY_SECTIONS or name not in kept or not (
                isinstance(section, type) and issubclass(section, Section)):
            continue
        try:
            section.model_validate(kept[name])
        except ValidationError:
            del kept[name]  # an older schema of a section the policy does not depend on
    try:
        return model.model_validate(kept)
    except ValidationError as err:
        raise PolicyFileError(f"{source}: its params do not hold with this version of the code "
                              f"({err.error_count()} problem(s); first: "
                              f"{'.'.join(map(str, err.errors()[0]['loc']))}: "
                              f"{err.errors()[0]['msg']}); retrain the policy (`dvc repro`)"
                              ) from None


def load_policy(folder: Path, skills_file: Path | None = None) -> LoadedPolicy:
    """Rebuild the modules of the policy exported to ``folder`` and load their weights.

    ``skills_file``: the skill model to rebuild around (default: the path recorded at export,
    relative to the repository root); it must be the file the policy was trained with.
    """
    import torch

    folder = Path(folder)
    description = read_description(folder)
    method = get_method(description["method"])
    params = recorded_params(description["params"], folder / POLICY_FILE)
    skills_file = Path(skills_file) if skills_file else REPO_ROOT / description["skill_model"]
    if not skills_file.is_file():
        raise PolicyFileError(f"{folder / POLICY_FILE}: its skill model {skills_file} does not "
                              "exist (`dvc repro` or `dvc pull` it)")
    if sha256_file(skills_file) != description["skill_model_sha256"]:
        raise PolicyFileError(f"{skills_file}: not the skill model this policy was trained with "
                              f"(SHA-256 {description['skill_model_sha256'][:12]}...); retrain "
                              "the policy (`dvc repro`) or pass the right file")
    trial = Trial(params, description["task"], int(description["seed"]),
                  SkillModelBlob.from_file(skills_file))
    config = method.build_config(trial)
    env = method.make_env(method.env_config(trial))
    try:
        built = config.get_multi_rl_module_spec(
            env=env, inference_only=description["inference_only"]).build()
    finally:
        env.close()
    modules = {}
    for module_id, name in description["modules"].items():
        path = folder / name
        if not path.is_file():
            raise PolicyFileError(f"{path}: missing (listed in {folder / POLICY_FILE})")
        module = built[module_id]
        try:
            module.load_state_dict(torch.load(path, weights_only=True))
        except RuntimeError as err:  # shapes or keys that do not match the rebuilt network
            raise PolicyFileError(f"{path}: does not fit the {method.name} module "
                                  f"{module_id!r}: {err}") from None
        modules[module_id] = module.eval()
    return LoadedPolicy(method=method, params=params, task=trial.task, seed=trial.seed,
                        env_steps=float(description["env_steps"]),
                        residual_weight=float(description["residual_weight"]),
                        skills=trial.skills, modules=modules)
