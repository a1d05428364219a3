"""The README's Python snippet runs as written (extracted from the file, not copied)."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_the_readme_has_one_python_snippet():
    assert len(_python_blocks()) == 1


def test_the_readme_snippet_runs_and_the_robot_stays_up(capsys):
    """The snippet drives the shipped pair for 2 s on the simulated Go1: it prints the
    mode, and the robot is still standing (trunk above 0.2 m) at the end."""
    scope: dict = {}
    exec(compile(_python_blocks()[0], str(README), "exec"), scope)
    printed = capsys.readouterr().out
    assert re.match(r"(learned|analytic|no_compliance|safe) \| ", printed), printed
    assert scope["robot"].data.qpos[2] > 0.2
    assert len(scope["out"].joint_targets) == 12


def test_the_readme_says_how_to_get_the_cpu_build_of_torch():
    """The commands name torch==2.13.0 (the CI's index gives the CPU build there); the
    text says how to take PyTorch's CPU wheel on a normal machine."""
    text = README.read_text()
    commands = [line for line in text.splitlines() if line.startswith("python3 -m venv")]
    assert len(commands) == 2 and all("pip install torch==2.13.0" in c for c in commands)
    assert "--index-url https://download.pytorch.org/whl/cpu" in text
