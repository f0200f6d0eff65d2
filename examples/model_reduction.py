"""Model reduction of the Table 1 actuator: error table and comparison figures.

Prints the errors of the series and second-order models against the exact model (eq. 14 corrected)
over 0.01-100 rad/s, and saves ``bode_full_vs_reduced.png`` and ``step_full_vs_reduced.png``.

Usage::

    python examples/model_reduction.py [OUTDIR]     # OUTDIR defaults to ./out
"""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402

import polyctl as pc  # noqa: E402
from polyctl import plotting  # noqa: E402
from polyctl.model import analysis  # noqa: E402


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0] if argv else "out")
    out.mkdir(parents=True, exist_ok=True)

    p = pc.ActuatorParams.paper()
    print(p.describe())
    print(f"\nexact DC gain Cm C (1 + h/delta) = {p.dc_gain * 1e3:.4f} mm/V\n")
    print(pc.error_table(pc.error_report(p)))

    models = analysis.default_models(p)
    cplt = plotting.bode_comparison_plot(analysis.bode_comparison_response(p, models))
    cplt.figure.savefig(out / "bode_full_vs_reduced.png", dpi=120)
    cplt = plotting.step_comparison_plot(analysis.step_comparison_response(p, models, t_end=20.0))
    cplt.figure.savefig(out / "step_full_vs_reduced.png", dpi=120)
    plt.close("all")
    print(f"\nfigures written to {out.resolve()}")


if __name__ == "__main__":
    main()
