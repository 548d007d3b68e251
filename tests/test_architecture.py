"""The package's layers import one way: the import-linter contract of pyproject.toml.

Every import counts, those inside functions too, so a later change cannot quietly add a cycle
(e.g. control importing poincare while poincare imports control).
"""
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# import-linter's own command, run from the repository root so that it analyses this checkout's
# walkbmi (it puts the working directory first on sys.path), without writing a cache there
LINT = ("import sys; from importlinter.cli import lint_imports; "
        "sys.exit(lint_imports(config_filename='pyproject.toml', no_cache=True, no_logo=True))")


def test_layers_import_one_way():
    proc = subprocess.run([sys.executable, "-c", LINT], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    report = proc.stdout + proc.stderr
    if proc.returncode != 0 or "1 kept, 0 broken" not in report:
        pytest.fail(report, pytrace=False)  # import-linter's report names each forbidden import
