"""A self-tuning loop around your own plant.

Any SISO ``control.TransferFunction`` of order 1 or 2 with relative degree one (a stable zero and a
known sign of ``b1``) can be the plant. Here the regulator is designed on a lightly damped model
``(0.5 s + 2)/(s^2 + 0.8 s + 4)`` (``STRSettings.for_plant``) and controls a true plant that differs
from it, ``(0.8 s + 3)/(s^2 + 1.5 s + 5)``, which is to follow ``G_m = 2/(s + 2)`` on a square wave.
``closed_loop`` wires the blocks with ``control.interconnect`` and ``control.input_output_response``
runs it from rest (the loop's zero state). The fixed law (frozen at the design model) runs beside
it; the script prints both RMS errors and the final estimates, and saves ``custom_loop.png``.

Run ``python examples/custom_loop.py``; figures go to ``$POLYCTL_EXAMPLES_OUT`` (default: a new
temporary folder).
"""

import os
import tempfile
from pathlib import Path

import control as ct
import matplotlib.pyplot as plt
import numpy as np

import polyctl as pc

OUT = Path(os.environ.get("POLYCTL_EXAMPLES_OUT") or tempfile.mkdtemp(prefix="polyctl-examples-"))


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    model = ct.tf([0.5, 2.0], [1.0, 0.8, 4.0], inputs="u", outputs="ym")   # what the design knows
    plant = ct.tf([0.8, 3.0], [1.0, 1.5, 5.0], inputs="u", outputs="ym")   # what the loop controls
    st = pc.STRSettings.for_plant(model, reference_model=ct.tf([2.0], [1.0, 2.0]))
    print(f"true plant [a1, a2, b1, b2] = [1.5, 5, 0.8, 3]; initial estimates {st.theta0}")
    T = np.linspace(0.0, 60.0, 3001)
    r = np.sign(np.sin(2 * np.pi * T / 20.0))     # square wave of unit amplitude
    fig, ax = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    for controller in ("str", "fixed"):
        loop = pc.closed_loop(plant, controller, settings=st)
        resp = ct.input_output_response(loop, T, [r, 0 * T])
        err = resp.outputs["y"] - resp.outputs["y_model"]
        late = T >= 40.0
        print(f"{controller:>5}: RMS error {np.sqrt(np.mean(err ** 2)):.3g} over 0-60 s, "
              f"{np.sqrt(np.mean(err[late] ** 2)):.3g} from 40 s (unit amplitude)")
        if controller == "str":
            print("       final estimates", np.round([resp.outputs[k][-1] for k in
                                                      ("a1_hat", "a2_hat", "b1_hat", "b2_hat")], 3))
        ax[0].plot(T, resp.outputs["y"], label=f"y ({controller})")
        ax[1].plot(T, err, label=controller)
    ax[0].plot(T, resp.outputs["y_model"], "k--", label="G_m r")
    ax[0].set_ylabel("output")
    ax[1].set_ylabel("y - G_m r")
    ax[1].set_xlabel("time [s]")
    for a in ax:
        a.legend(fontsize=8)
        a.grid(alpha=0.3)
    fig.savefig(OUT / "custom_loop.png", dpi=120)
    plt.close("all")
    print(f"figure written to {OUT}")


if __name__ == "__main__":
    main()
