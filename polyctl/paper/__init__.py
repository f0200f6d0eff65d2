"""The paper's figures and the ``polyctl reproduce`` job, apart from the library."""

from . import figures

__all__ = ["figures"]
