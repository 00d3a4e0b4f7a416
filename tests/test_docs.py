"""The documentation site: ``mkdocs build --strict`` (no broken link or anchor, every API page renders) and an
API reference that covers every public name."""
from __future__ import annotations

import os
import pathlib
import re
import subprocess
import sys

import tendency

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_mkdocs_build_strict(tmp_path):
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    out = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
                         cwd=ROOT, capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    reference = (tmp_path / "site" / "reference" / "index.html").read_text()
    assert 'id="tendency.api.evaluate"' in reference and "Parameters" in reference


def test_every_public_name_is_in_the_reference():
    """``from tendency import NAME``: each one has its ``::: module.NAME`` entry in docs/reference.md, and every
    page of docs/ is in the site's navigation."""
    reference = (ROOT / "docs" / "reference.md").read_text()
    documented = {entry.rsplit(".", 1)[-1] for entry in re.findall(r"^::: ([\w.]+)$", reference, flags=re.M)}
    missing = sorted(set(tendency.__all__) - {"__version__"} - documented)
    assert not missing, f"docs/reference.md lacks {missing}"
    nav = (ROOT / "mkdocs.yml").read_text()
    pages = sorted(p.name for p in (ROOT / "docs").glob("*.md"))
    assert [p for p in pages if f": {p}" not in nav] == []
