"""README's two commands stay true: CI runs the second one verbatim."""
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _commands():
    text = (ROOT / "README.md").read_text()
    block = text.split("```bash\n", 1)[1].split("```", 1)[0]
    return [line for line in block.splitlines() if line.strip()]


def test_readme_starts_with_two_commands():
    cmds = _commands()
    assert len(cmds) == 2
    assert "walkbmi design" in cmds[0]
    assert "pytest" in cmds[1] and "--nbmake" in cmds[1]


def test_ci_runs_readme_test_command():
    assert _commands()[1] in (ROOT / ".ci" / "run").read_text()
