"""The package's architecture as import-linter contracts (pyproject.toml, ``[tool.importlinter]``): each layer
imports only from the layers below it, and no package's modules import each other in a circle."""
from __future__ import annotations

import pathlib
import shutil
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_import_contracts_are_kept():
    lint = shutil.which("lint-imports", path=str(pathlib.Path(sys.executable).parent)) or shutil.which("lint-imports")
    assert lint is not None, "import-linter is part of the test extra (pip install -e '.[test]')"
    out = subprocess.run([lint, "--no-cache"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
    assert "2 kept, 0 broken" in out.stdout


def test_a_planted_upward_import_breaks_the_layers(tmp_path):
    """The contract can fail: a planning module importing the evaluation layer is reported."""
    src = tmp_path / "src"
    shutil.copytree(ROOT / "src" / "tendency", src / "tendency", ignore=shutil.ignore_patterns("__pycache__"))
    (src / "tendency" / "planning" / "upward.py").write_text("from tendency.evaluation import runner  # noqa\n")
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    lint = shutil.which("lint-imports", path=str(pathlib.Path(sys.executable).parent)) or shutil.which("lint-imports")
    out = subprocess.run([lint, "--no-cache"], cwd=tmp_path, capture_output=True, text=True, timeout=300,
                         env={"PYTHONPATH": str(src), "PATH": "/usr/bin:/bin"})
    assert out.returncode != 0
    assert "tendency.planning is not allowed to import tendency.evaluation" in out.stdout
