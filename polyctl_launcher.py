"""The ``polyctl`` console script: a first line at once, then :func:`polyctl.cli.main`.

Importing :mod:`polyctl` loads python-control, NumPy and SciPy, which takes seconds. This module
imports none of them: ``polyctl --version``, ``polyctl``, ``polyctl -h`` are answered here from the
package metadata and the list of commands, and any command but its ``-h`` prints a line naming
itself (to stderr, unless ``--quiet``) before the import starts. :func:`polyctl.cli.main` then parses the
arguments and runs the command.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from importlib import metadata

__all__ = ["COMMANDS", "main"]

#: The commands of :func:`polyctl.cli.main` and their one-line help, in the order of its help.
COMMANDS = {
    "reproduce": "reproduce the paper's figures and metrics",
    "bode": "exact against reduced models: Bode and step figures, error table (CSV, JSON)",
    "simulate": "one closed-loop run: figure, metrics (JSON), time series (CSV)",
    "identify": "fit the physical parameters to measured time data: parameters with standard "
                "errors (JSON), figure",
    "identify-impedance": "fit the physical parameters to an impedance spectrum: parameters with "
                          "standard errors (JSON), figure",
    "export-c": "C99 code (one header, one source) of a digital regulator from its settings "
                "(JSON of polyctl.codegen.save_settings)",
    "params": "print Table 1 parameters and derived quantities",
}


def version() -> str:
    """The installed version of the ``polyctl`` distribution (``"0+unknown"`` when not installed).

    Returns
    -------
    str
        As :data:`polyctl.__version__`, read from the package metadata without importing
        :mod:`polyctl`.

    Examples
    --------
    >>> version() != ""
    True
    """
    try:
        return metadata.version("polyctl")
    except metadata.PackageNotFoundError:  # a source tree that is not installed
        return "0+unknown"


def parser() -> argparse.ArgumentParser:
    """The top level of the ``polyctl`` parser: ``--version``, ``-h`` and the commands' names.

    It prints the same help as :func:`polyctl.cli.main` with no command; the commands' own
    options are those of :func:`polyctl.cli.main`.

    Returns
    -------
    argparse.ArgumentParser

    Examples
    --------
    >>> parser().format_usage()
    'usage: polyctl [-h] [--version] COMMAND ...\\n'
    """
    p = argparse.ArgumentParser(
        prog="polyctl",
        description="Control design for conjugated-polymer (polypyrrole trilayer) actuators.",
        epilog="Each command writes its figures and numbers into --out. 'polyctl COMMAND -h' "
               "lists a command's options.")
    p.add_argument("--version", action="version", version=f"polyctl {version()}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name, text in COMMANDS.items():
        sub.add_parser(name, help=text)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``polyctl`` command line, printing a first line before the heavy imports.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments after the program name; None reads ``sys.argv[1:]``.

    Returns
    -------
    int
        The exit status of :func:`polyctl.cli.main`; 0 for the help. ``--version`` and
        ``-h``/``--help`` raise ``SystemExit(0)``, as argparse does.

    Examples
    --------
    >>> import contextlib, io
    >>> out = io.StringIO()
    >>> with contextlib.redirect_stdout(out):
    ...     status = main([])
    >>> status, out.getvalue().startswith("usage: polyctl")
    (0, True)
    """
    args = list(sys.argv[1:] if argv is None else argv)
    if not args:
        parser().print_help()
        return 0
    if args[0] in ("-h", "--help", "--version"):
        parser().parse_args(args[:1])  # prints the help or the version and exits with 0
    asks_help = any(a in ("-h", "--help") for a in args[1:])
    if args[0] in COMMANDS and "--quiet" not in args and not asks_help:
        print(f"polyctl {args[0]}: starting (loading python-control, numpy, scipy)...",
              file=sys.stderr, flush=True)
    from polyctl.cli import main as cli_main

    return cli_main(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
