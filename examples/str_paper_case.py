"""The self-tuning regulator on the paper's case.

The Table 1 actuator tracks a two-sine reference through the reference model ``G_m = 2.25/(s +
1.5)^2`` while its diffusion coefficient D drops 20% at t = 10 s. The self-tuning regulator (STR) is
run beside the fixed model-following law designed on the nominal plant; the script prints their RMS
tracking errors before the change and from 15 s on, relative to the reference amplitude, and saves
``str_paper_case.png``.

Run ``python examples/str_paper_case.py``; figures go to ``$POLYCTL_EXAMPLES_OUT`` (default: a new
temporary folder).
"""

import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt

import polyctl as pc

OUT = Path(os.environ.get("POLYCTL_EXAMPLES_OUT") or tempfile.mkdtemp(prefix="polyctl-examples-"))


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    sc = pc.scenarios.paper()                     # Table 1, D x 0.8 from t = 10 s, 30 s
    runs = {c: pc.simulate(sc, controller=c) for c in ("str", "fixed")}
    for c, res in runs.items():
        m = res.metrics
        print(f"{c:>5}: RMS error t < 10 s {100 * m['rms_err_before_rel']:.2f}%, "
              f"t >= 15 s {100 * m['rms_err_after_rel']:.2f}% of the reference, "
              f"max |V| {m['max_abs_V']:.3f} V")
    ratio = runs["str"].metrics["rms_err_after"] / runs["fixed"].metrics["rms_err_after"]
    print(f"STR / fixed, RMS error from 15 s: {ratio:.3f}")
    a1, a2, b1, b2 = runs["str"].theta[:, -1]
    print(f"final STR estimates: a1 {a1:.4g}, a2 {a2:.4g}, b1 {b1:.4g}, b2 {b2:.4g}")

    cplt = pc.plotting.controllers_plot(list(runs.values()))
    cplt.figure.savefig(OUT / "str_paper_case.png", dpi=120)
    plt.close("all")
    print(f"figure written to {OUT}")


if __name__ == "__main__":
    main()
