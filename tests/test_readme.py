"""Every Python snippet in the README runs, in order, in one namespace (as a reader would paste
them into a notebook)."""

import pathlib
import re

import matplotlib
import pytest

matplotlib.use("Agg")

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"^```python\n(.*?)^```", README.read_text(), flags=re.S | re.M)


def test_the_readme_has_python_snippets():
    assert len(BLOCKS) >= 3


@pytest.fixture(scope="module")
def namespace():
    return {}


@pytest.mark.parametrize("i", range(len(BLOCKS)))
def test_readme_snippet_runs(i, namespace):
    code = compile(BLOCKS[i], f"README.md python block {i + 1}", "exec")
    exec(code, namespace)
    matplotlib.pyplot.close("all")
