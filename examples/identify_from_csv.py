"""Identification of the physical parameters from a CSV of measured data.

A voltage-step experiment is simulated on an actuator that differs from Table 1 (D x 0.7, C x 1.2,
Cm x 0.9), with 0.5% measurement noise, and written to ``step.csv`` (columns ``time`` [s], ``V``
[V], ``y`` [m]) in a temporary folder, as a data logger would. The script then reads the CSV back,
fits D, C and Cm with ``polyctl.identify.fit_step_response`` (R held: the displacement alone cannot
separate Cm, R and C), prints the fit with its standard errors against the truth, designs the
regulator for the fitted plant, and saves ``identification.png``.

Run ``python examples/identify_from_csv.py``; figures go to ``$POLYCTL_EXAMPLES_OUT`` (default: a
new temporary folder). ``polyctl identify step.csv`` does the same fit from the command line.
"""

import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import polyctl as pc

OUT = Path(os.environ.get("POLYCTL_EXAMPLES_OUT") or tempfile.mkdtemp(prefix="polyctl-examples-"))


def record_experiment(path: Path) -> pc.ActuatorParams:
    """Write the CSV of a simulated noisy voltage-step experiment; return the true parameters."""
    truth = pc.ActuatorParams.paper().scaled(D=0.7, C=1.2, Cm=0.9)
    t = np.arange(0.0, 15.0, 0.01)                           # 100 Hz for 15 s
    V = np.where(t >= 1.0, 0.5, 0.0)                         # a 0.5 V step at 1 s
    y = pc.model.plant.zoh_response(truth, t, V, n_modes=40)
    y = y + 0.005 * np.max(np.abs(y)) * np.random.default_rng(7).standard_normal(t.size)
    np.savetxt(path, np.column_stack([t, V, y]), delimiter=",", header="time,V,y", comments="",
               fmt="%.10g")
    return truth


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        csv_path = Path(tmp) / "step.csv"
        truth = record_experiment(csv_path)
        data = np.genfromtxt(csv_path, delimiter=",", names=True)
    print(f"{data.size} samples of {', '.join(data.dtype.names)}")

    fit = pc.identify.fit_step_response(data["time"], data["V"], data["y"], fit=("D", "C", "Cm"))
    print(fit.summary())
    for k in fit.free:
        est, true, se = getattr(fit.params, k), getattr(truth, k), fit.stderr[k]
        print(f"{k:>3}: fitted {est:.5g}, true {true:.5g}, error {(est - true) / se:+.2f} "
              f"standard errors")
    st = fit.design()                                        # STRSettings for the fitted plant
    print("regulator for the fitted plant: theta0 = [a1, a2, b1, b2] =",
          ", ".join(f"{v:.4g}" for v in st.theta0))

    cplt = fit.plot()
    cplt.figure.savefig(OUT / "identification.png", dpi=120)
    plt.close("all")
    print(f"figure written to {OUT}")


if __name__ == "__main__":
    main()
