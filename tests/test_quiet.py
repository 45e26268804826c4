"""The stages' output: known harmless third-party notices are gone, everything else still shows."""

from __future__ import annotations

import subprocess
import sys

from repo_copy import stage_env  # tests/repo_copy.py

SCRIPT = """
import logging
import pipeline.envs  # imports gymnasium-robotics, which prints its Adroit notice on import
from pipeline.runtime import init_ray, shutdown_ray
init_ray(1)
shutdown_ray()
logging.getLogger("ray.tune.utils.util").warning("Install gputil for GPU system monitoring.")
logging.getLogger("ray.tune.utils.util").warning("an unrelated warning still shows")
logging.getLogger("ray.rllib.algorithms.sac.sac").warning(
    "You are running SAC on the new API stack! This is the new default behavior")
"""


def test_the_known_notices_are_silenced_and_other_warnings_are_not():
    result = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                            timeout=300, env=stage_env())
    assert result.returncode == 0, result.stderr[-3000:]
    output = result.stdout + result.stderr
    assert "AdroitHand" not in output
    assert "Token authentication is enabled" not in output
    assert "Install gputil" not in output and "new API stack" not in output
    assert "an unrelated warning still shows" in output
