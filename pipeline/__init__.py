"""ReSkill pipeline: the library behind the DVC stages (see README.md and DESIGN.md)."""

import os as _os
import tempfile as _tempfile

# Third-party caches go to the system temp dir instead of the user's home, and no library phones
# home (a closed network: only package registries are reachable). Set before any of them is
# imported; a value the user set wins.
_CACHE = _os.path.join(_tempfile.gettempdir(), "reskill-cache")
for _key, _value in {
    "MPLCONFIGDIR": _os.path.join(_CACHE, "matplotlib"),
    "MESA_SHADER_CACHE_DIR": _os.path.join(_CACHE, "mesa"),
    "MLFLOW_DISABLE_TELEMETRY": "true",
    "RAY_USAGE_STATS_ENABLED": "0",
    "DVC_NO_ANALYTICS": "1",
}.items():
    _os.environ.setdefault(_key, _value)

# MuJoCo renders (evaluation GIFs) offscreen. Its default, GLFW, needs a display: on a headless
# Linux machine pick EGL, as `make` does. This also covers Ray workers on nodes of a cluster
# joined through RAY_ADDRESS, which start with the node's environment, not the driver's.
import sys as _sys

if _sys.platform.startswith("linux") and not _os.environ.get("DISPLAY"):
    _os.environ.setdefault("MUJOCO_GL", "egl")

# Notices every worker would repeat that do not concern this project (listed in pipeline/quiet.py).
from pipeline.quiet import silence_known_notices as _silence_known_notices  # noqa: E402

_silence_known_notices()
