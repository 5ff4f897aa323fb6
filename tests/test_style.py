"""The repository's layout belongs to the formatter: every Python file is as
``ruff format`` writes it and lint-clean (``make lint`` runs the same)."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ["sdf_fracture", "tests", "benchmarks", "gallery", "patterns"]


def _ruff(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ruff", *args, *FOLDERS], cwd=ROOT, capture_output=True, text=True)


@pytest.mark.skipif(
    shutil.which("ruff") is None
    and subprocess.run([sys.executable, "-m", "ruff", "--version"], capture_output=True).returncode != 0,
    reason="ruff is not installed (pip install -e .[test])",
)
def test_code_is_formatted_and_lint_clean():
    fmt = _ruff("format", "--check")
    assert fmt.returncode == 0, f"run `ruff format {' '.join(FOLDERS)}`:\n{fmt.stdout}{fmt.stderr}"
    lint = _ruff("check")
    assert lint.returncode == 0, lint.stdout + lint.stderr
    markers = ("fmt" + ": skip", "fmt" + ": off")  # spelled apart so that this file holds neither
    marked = [
        str(p.relative_to(ROOT))
        for f in FOLDERS
        for p in (ROOT / f).rglob("*.py")
        if any(m in p.read_text() for m in markers)
    ]
    assert not marked, f"hand layout kept from the formatter in {marked}"
