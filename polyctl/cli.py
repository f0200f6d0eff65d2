"""Command line: ``polyctl reproduce --out DIR`` and ``polyctl params``."""

from __future__ import annotations

import argparse
import sys

from .model.params import ActuatorParams
from .paper.figures import reproduce

__all__ = ["main"]


def _horizon(text: str) -> float:
    try:
        v = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from exc
    if not v > 15.0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite duration > 15 [s] (the change at 10 s "
                                         f"plus 5 s of settling), got {text!r}")
    return v


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="polyctl",
        description="Control design for conjugated-polymer (polypyrrole trilayer) actuators.")
    sub = parser.add_subparsers(dest="command", required=True)
    rep = sub.add_parser("reproduce", help="reproduce the paper's figures and metrics")
    rep.add_argument("--out", default="out", help="output folder (default: ./out)")
    rep.add_argument("--t-end", type=_horizon, default=30.0,
                     help="closed-loop horizon [s], > 15 (default 30)")
    rep.add_argument("--engine", choices=["sampled", "interconnect"], default=None,
                     help="simulation engine (default: sampled)")
    rep.add_argument("--quiet", action="store_true", help="print nothing")
    sub.add_parser("params", help="print Table 1 parameters and derived quantities")
    args = parser.parse_args(argv)

    if args.command == "reproduce":
        reproduce(args.out, t_end=args.t_end, engine=args.engine, verbose=not args.quiet)
        return 0
    if args.command == "params":
        p = ActuatorParams.paper()
        print(p.describe())
        print(f"DC gain Cm C (1 + h/delta) = {p.dc_gain:.4g} m/V")
        print(f"diffusion poles p0, p1 = {p.diffusion_pole(0):.4g}, {p.diffusion_pole(1):.4g} rad/s")
        return 0
    return 2  # pragma: no cover


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
