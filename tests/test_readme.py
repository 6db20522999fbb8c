"""The README's set-up commands are the ones CI runs and the CLI knows."""

import re

from conftest import REPO


def _readme_commands():
    block = re.search(r"## Set-up: two commands.*?```bash\n(.*?)```", (REPO / "README.md").read_text(), re.S).group(1)
    return [line for line in block.splitlines() if line and not line.startswith("#")]


def test_readme_has_two_setup_commands():
    cmds = _readme_commands()
    assert len(cmds) == 2
    assert "wmigraph demo" in cmds[0] and "pytest" in cmds[1]


def test_ci_runs_the_readme_test_command_verbatim():
    assert _readme_commands()[1] in (REPO / ".ci" / "run").read_text().splitlines()
