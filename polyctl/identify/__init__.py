"""Identification of the actuator's physical parameters from measured data."""

from ._legacy import *  # noqa: F401,F403
from ._legacy import __all__  # noqa: F401
