"""Shared fixtures for the polyctl tests.

The matplotlib backend is forced to Agg before anything imports pyplot, so plots run headless.
"""

import sys

import matplotlib

matplotlib.use("Agg")

import pytest  # noqa: E402

import polyctl as pc  # noqa: E402


@pytest.fixture(scope="session")
def table1():
    """The Table 1 parameter set as returned by :meth:`polyctl.ActuatorParams.paper`."""
    return pc.ActuatorParams.paper()


@pytest.fixture(autouse=True)
def _close_figures():
    """Close every matplotlib figure a test leaves open (if pyplot was imported at all)."""
    yield
    plt = sys.modules.get("matplotlib.pyplot")
    if plt is not None:
        plt.close("all")


def pytest_addoption(parser):
    parser.addoption("--without-numba", action="store_true", default=False,
                     help="run as if numba were not installed: the sampled engine's default "
                          "backend is then the NumPy loop")


def pytest_configure(config):
    if config.getoption("--without-numba"):
        from polyctl import compiled

        compiled.AVAILABLE = False
        compiled.TURNED_OFF = True
