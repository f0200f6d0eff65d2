"""Monte Carlo robustness study: STR against the fixed law under random parameter changes.

Draws 40 actuators whose D, R, C and Cm change at t = 10 s by log-normal factors (the default
spreads of ``polyctl.montecarlo.monte_carlo``), runs the self-tuning regulator and the fixed law on
each (sampled engine, one batch), prints the summary table of the tracking errors (% of the reference
amplitude) and the share of draws the STR wins, and saves ``monte_carlo.png``.

Run ``python examples/monte_carlo.py``; figures go to ``$POLYCTL_EXAMPLES_OUT`` (default: a new
temporary folder). Raise ``n`` for a real study (10,000 draws take about half a minute).
"""

import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt

import polyctl as pc

OUT = Path(os.environ.get("POLYCTL_EXAMPLES_OUT") or tempfile.mkdtemp(prefix="polyctl-examples-"))


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    mc = pc.montecarlo.monte_carlo(n=40, seed=1, progress=False)
    print(mc.table())
    print(f"{mc.n} draws x {len(mc.controllers)} controllers in {mc.wall_time:.1f} s")

    cplt = pc.plotting.monte_carlo_plot(mc)
    cplt.figure.savefig(OUT / "monte_carlo.png", dpi=120)
    plt.close("all")
    print(f"figure written to {OUT}")


if __name__ == "__main__":
    main()
