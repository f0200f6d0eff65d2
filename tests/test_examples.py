"""Every script of examples/ runs to the end headless and prints its numbers."""

import ast
import os
import pathlib
import subprocess
import sys

import pytest

EXAMPLES = sorted((pathlib.Path(__file__).resolve().parents[1] / "examples").glob("*.py"))


def test_there_are_examples():
    assert len(EXAMPLES) >= 6


@pytest.mark.parametrize("script", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_runs(script, tmp_path):
    doc = ast.get_docstring(ast.parse(script.read_text()))
    assert doc and doc.splitlines()[0].strip(), "a module docstring with a title line"
    env = dict(os.environ, MPLBACKEND="Agg", POLYCTL_EXAMPLES_OUT=str(tmp_path))
    # each script is meant to finish within 30 s; the timeout leaves room for a first numba
    # compilation on a loaded machine
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip(), "prints its key numbers"
    assert any(tmp_path.glob("*.png")), "saves its figures into POLYCTL_EXAMPLES_OUT"
