"""Bode and step response of the exact model against its reductions.

Prints the errors of the truncated series (eq. 16) and of every second-order reduction against the
exact model of the Table 1 actuator (eq. 14 corrected) over 0.01-100 rad/s, and saves
``bode_full_vs_reduced.png`` and ``step_full_vs_reduced.png``.

Run ``python examples/model_reduction.py``; figures go to ``$POLYCTL_EXAMPLES_OUT`` (default: a new
temporary folder).
"""

import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt

import polyctl as pc
from polyctl import plotting
from polyctl.model import analysis

OUT = Path(os.environ.get("POLYCTL_EXAMPLES_OUT") or tempfile.mkdtemp(prefix="polyctl-examples-"))


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    p = pc.ActuatorParams.paper()
    print(p.describe())
    print(f"\nexact DC gain Cm C (1 + h/delta) = {p.dc_gain * 1e3:.4f} mm/V\n")
    print(pc.error_table(pc.error_report(p)))

    models = analysis.default_models(p)           # series N = 1, 2, 3 and the "paper", "dc", "fit" reductions
    cplt = plotting.bode_comparison_plot(analysis.bode_comparison_response(p, models))
    cplt.figure.savefig(OUT / "bode_full_vs_reduced.png", dpi=120)
    cplt = plotting.step_comparison_plot(analysis.step_comparison_response(p, models, t_end=20.0))
    cplt.figure.savefig(OUT / "step_full_vs_reduced.png", dpi=120)
    plt.close("all")
    print(f"\nfigures written to {OUT}")


if __name__ == "__main__":
    main()
