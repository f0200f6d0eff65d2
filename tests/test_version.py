"""One version: pyproject.toml's, read by polyctl.__version__ and heading the changelog."""

import pathlib
import re

import polyctl

ROOT = pathlib.Path(__file__).resolve().parents[1]


def pyproject_version() -> str:
    """``version`` of the ``[project]`` table (tomllib is not in Python 3.10)."""
    text = (ROOT / "pyproject.toml").read_text()
    project = re.search(r"^\[project\]\n(.*?)(?=^\[)", text, flags=re.S | re.M).group(1)
    return re.search(r'^version\s*=\s*"([^"]+)"', project, flags=re.M).group(1)


def test_version_is_the_pyproject_version():
    # an editable install reads the metadata written at install time: reinstall after a bump
    assert polyctl.__version__ == pyproject_version()


def test_version_heads_the_changelog():
    dated = re.findall(r"^## \[(\d+\.\d+\.\d+)\] - (\d{4}-\d{2}-\d{2})$",
                       (ROOT / "CHANGELOG.md").read_text(), flags=re.M)
    assert dated, "the changelog has dated releases"
    assert dated[0][0] == polyctl.__version__
