"""Shell completion (argcomplete) of every omni-* command, as bash asks for it."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest


@pytest.mark.parametrize(
    ("module", "line", "expected"),
    [
        ("tools.fleet", "omni-fleet st", {"start", "status", "stop"}),
        ("tools.fleet", "omni-fleet status --j", {"--json"}),
        ("tools.sim", "omni-sim --expect", {"--expect-failure"}),
        ("tools.calibrate", "omni-calibrate w", {"wheels"}),
        ("tools.doctor", "omni-doctor --skip c", {"can", "camera", "certificates", "clock"}),
        ("tools.doctor", "omni-doctor --skip can,c", {"can,camera", "can,certificates", "can,clock"}),
        ("robot_agent.cli", "omni-agent --start-p", {"--start-pose"}),
    ],
)
def test_the_shell_completes_commands_and_options(tmp_path, module, line, expected):
    answer = tmp_path / "completions"
    env = {
        **os.environ,
        "_ARGCOMPLETE": "1",
        "COMP_LINE": line,
        "COMP_POINT": str(len(line)),
        "_ARGCOMPLETE_STDOUT_FILENAME": str(answer),
    }
    done = subprocess.run([sys.executable, "-m", module], env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert {word.strip() for word in answer.read_text().split("\013")} == expected  # a single one ends in " "
