"""Typed parameters: the one place that reads ``params.yaml`` and rejects bad input.

``params.yaml`` holds the default (laptop) scale. ``params/<scale>.yaml`` files are overlays: they
may only change keys that ``params.yaml`` already has, and the top-level ``scale`` key picks which
overlay is merged in (``make run SCALE=smoke`` sets it). Every section is a frozen pydantic model
that forbids unknown keys, so a typo anywhere stops a stage before any work starts, with a message
that names the key, the value and what is allowed.

This module only composes: each section is defined beside the code that owns it (below, in the
order the data flows), and each registered method adds its own sections to ``rl``
(``Method.sections``). Checks that need more than one section are the sections' own
``cross_checks``, run here once every section is valid by itself.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ValidationError, create_model, model_validator

import pipeline.rl.methods  # noqa: F401  (registers the built-in methods and their sections)
from pipeline.bc.params import BCParams
from pipeline.collect_params import CollectParams
from pipeline.envs.params import EnvsParams
from pipeline.exploration.params import ExplorationParams
from pipeline.noise import NoiseParams
from pipeline.paths import DEFAULT_PARAMS, REPO_ROOT  # noqa: F401  (stages import them here too)
from pipeline.report.params import ReportParams
from pipeline.rl.methods.base import method_sections
from pipeline.rl.params import RLParams as RLSettings
from pipeline.runtime import RunParams
from pipeline.sections import Section
from pipeline.skills.params import SkillsParams

SCALES = ("default", "smoke", "paper")


class ParamsFile(Section):
    """The whole file: one section per layer. ``rl`` is ``RLSettings`` plus the registered
    methods' sections (``params_model``)."""

    scale: Literal["default", "smoke", "paper"] = "default"
    run: RunParams = RunParams()
    envs: EnvsParams = EnvsParams()
    noise: NoiseParams = NoiseParams()
    collect: CollectParams = CollectParams()
    skills: SkillsParams = SkillsParams()
    bc: BCParams = BCParams()
    rl: RLSettings = RLSettings()
    exploration: ExplorationParams = ExplorationParams()
    report: ReportParams = ReportParams()

    @model_validator(mode="after")
    def _names_refer_to_things_that_exist(self) -> ParamsFile:
        problems = [problem for name in type(self).model_fields
                    if isinstance(section := getattr(self, name), Section)
                    for problem in section.cross_checks(self)]
        if problems:
            # one problem per line: the messages themselves contain "; allowed: ..."
            raise ValueError("\n".join(f"{k} = {v!r}: {why}" for k, v, why in problems))
        return self


def params_model() -> type[ParamsFile]:
    """The ``Params`` class for the methods registered now: ``rl`` gets each method's sections."""
    sections = method_sections()
    key = tuple((name, id(default)) for name, default in sections.items())
    if key not in _COMPOSED:
        rl = create_model("RLParams", __base__=RLSettings, __module__=__name__,
                          **{name: (type(default), default) for name, default in sections.items()})
        _COMPOSED[key] = create_model("Params", __base__=ParamsFile, __module__=__name__,
                                      rl=(rl, rl()))
    return _COMPOSED[key]


_COMPOSED: dict[tuple, type[ParamsFile]] = {}


Params = params_model()
"""The parameter file with the built-in methods' sections (``load_params`` also knows methods
registered later)."""
RLParams = Params.model_fields["rl"].annotation
"""Its ``rl`` section's class. Bound by name so that pickle finds the composed classes
(``pipeline.config.Params``, ``pipeline.config.RLParams``): the exploration and report stages
send params to worker processes."""


class ParamsError(ValueError):
    """A parameter file is unreadable, has an unknown key, or a value out of range."""


def load_params(path: str | Path = DEFAULT_PARAMS, scale: str | None = None) -> Params:
    """Read ``path``, merge the overlay of its (or the given) scale, validate, return it typed."""
    path = Path(path)
    base = _read_yaml(path)
    scale = scale if scale is not None else base.get("scale", "default")
    if scale not in SCALES:
        raise ParamsError(f"{path}: scale = {scale!r}: allowed values are {', '.join(SCALES)}")
    overlay_path = path.parent / "params" / f"{scale}.yaml"
    merged = _merge(dict(base, scale=scale), _read_yaml(overlay_path), overlay_path, ())
    source = str(path) if scale == "default" else f"{path} + params/{scale}.yaml"
    return validate_params(merged, source)


def validate_params(data: dict[str, Any], source: str = "params") -> Params:
    """Validate an already merged parameter tree; ``source`` names it in the error message."""
    try:
        return params_model().model_validate(data)
    except ValidationError as err:
        raise ParamsError(_describe(err, source)) from None


def load_or_exit(path: str | Path = DEFAULT_PARAMS, scale: str | None = None) -> Params:
    """For stages: the validated parameters (of ``scale``, default the file's), or a
    one-paragraph error and exit status 2."""
    try:
        return load_params(path, scale)
    except ParamsError as err:
        print(f"error: bad parameters\n{err}", file=sys.stderr)
        raise SystemExit(2) from None


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ParamsError(f"parameter file {path} does not exist") from None
    except yaml.YAMLError as err:
        raise ParamsError(f"{path} is not valid YAML: {err}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ParamsError(f"{path}: the top level must be a mapping, got {type(data).__name__}")
    return data


def _merge(base: dict, overlay: dict, overlay_path: Path, where: tuple) -> dict:
    """Deep-merge ``overlay`` into ``base``; an overlay may not invent keys."""
    merged = dict(base)
    for key, value in overlay.items():
        here = ".".join(map(str, (*where, key)))
        if key not in base:
            known = ", ".join(sorted(map(str, base))) or "(none)"
            raise ParamsError(
                f"{overlay_path}: unknown key {here!r}: an overlay may only change keys that "
                f"params.yaml has; known here: {known}"
            )
        if isinstance(value, dict) and isinstance(base[key], dict):
            merged[key] = _merge(base[key], value, overlay_path, (*where, key))
        else:
            merged[key] = value
    return merged


def _describe(err: ValidationError, source: str) -> str:
    lines = []
    for e in err.errors():
        key = ".".join(str(part) for part in e["loc"]) or "(top level)"
        if e["type"] == "value_error" and not e["loc"]:
            lines.extend(f"  {part}" for part in str(e["ctx"]["error"]).splitlines())
            continue
        if e["type"] == "extra_forbidden":
            lines.append(f"  {key} = {e['input']!r}: unknown key ({_allowed_keys(e['loc'])})")
        else:
            lines.append(f"  {key} = {e['input']!r}: {e['msg']}")
    return f"{source}: {len(lines)} invalid parameter(s)\n" + "\n".join(lines)


def _allowed_keys(loc: tuple) -> str:
    """The keys allowed beside an unknown one, found by walking the model along ``loc``."""
    model: Any = params_model()
    for part in loc[:-1]:
        field = getattr(model, "model_fields", {}).get(part)
        if field is None:
            # inside a dict of sections (e.g. per-env parameters): the value type is the model
            args = getattr(model, "__args__", ())
            model = args[-1] if args else None
            if model is None:
                return "see params.yaml"
            continue
        model = field.annotation
        args = [a for a in getattr(model, "__args__", ()) if isinstance(a, type)]
        if not (isinstance(model, type) and issubclass(model, BaseModel)) and args:
            model = args[-1]
    fields = getattr(model, "model_fields", None)
    return "allowed: " + ", ".join(fields) if fields else "see params.yaml"


def set_scale(scale: str, path: str | Path = DEFAULT_PARAMS) -> None:
    """Rewrite the ``scale:`` line of ``path`` in place (comments kept), after validating."""
    path = Path(path)
    load_params(path, scale=scale)  # refuse a scale whose merged parameters are invalid
    text = path.read_text()
    new, count = re.subn(r"(?m)^scale:.*$", f"scale: {scale}", text, count=1)
    if count == 0:
        new = f"scale: {scale}\n" + text
    if new != text:
        tmp = path.with_suffix(".yaml.tmp")
        tmp.write_text(new)
        tmp.replace(path)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m pipeline.config", description="Check or switch the pipeline's parameters."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    check = sub.add_parser("check", help="validate params.yaml (+ its scale overlay), print them")
    check.add_argument("--params", default=str(DEFAULT_PARAMS))
    switch = sub.add_parser("set-scale", help="set the scale that params.yaml selects")
    switch.add_argument("scale", choices=SCALES)
    switch.add_argument("--params", default=str(DEFAULT_PARAMS))
    args = parser.parse_args(argv)
    try:
        if args.command == "check":
            print(yaml.safe_dump(load_params(args.params).model_dump(), sort_keys=False), end="")
        else:
            set_scale(args.scale, args.params)
            print(f"{args.params}: scale = {args.scale}")
    except ParamsError as err:
        print(f"error: bad parameters\n{err}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
