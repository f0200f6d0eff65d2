"""A real-time loop with DigitalSTR: one measurement in, one voltage out, every sample.

``DigitalSTR.step(y, r)`` is the code a real-time controller calls at each tick. Here the loop runs
against the Table 1 actuator discretised exactly (zero-order hold at 10 ms, with the STR's own
modal plant), with measurement noise of 0.2% of the reference amplitude and a dropped sample every
second (the sensor returns NaN: estimates are held, the voltage stays finite), and D drops 20% at
t = 10 s. The script prints the RMS tracking error against the reference model, the voltage range,
the cost of a step, and saves ``realtime_digital_str.png``.

Run ``python examples/realtime_digital_str.py``; figures go to ``$POLYCTL_EXAMPLES_OUT`` (default: a
new temporary folder).
"""

import os
import tempfile
import time
from pathlib import Path

import control as ct
import matplotlib.pyplot as plt
import numpy as np

import polyctl as pc

OUT = Path(os.environ.get("POLYCTL_EXAMPLES_OUT") or tempfile.mkdtemp(prefix="polyctl-examples-"))

DT = 1e-2        # [s] sample time
T_END = 30.0     # [s]


def sampled_plant(p: pc.ActuatorParams) -> ct.StateSpace:
    """The actuator's modal plant, discretised exactly under a zero-order hold at DT."""
    return ct.sample_system(pc.modal_plant(p, n_modes=20), DT, method="zoh")


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    p = pc.ActuatorParams.paper()
    before, after = sampled_plant(p), sampled_plant(p.scaled(D=0.8))   # D x 0.8 from 10 s
    k_change = round(10.0 / DT)
    d = pc.DigitalSTR(p, dt=DT, v_limit=1.0)
    t = np.arange(0.0, T_END + DT / 2, DT)
    r = pc.references.paper_reference()(t)                 # [m], two sines of 0.1 mm peak
    amp = np.max(np.abs(r))
    noise = 0.002 * amp * np.random.default_rng(0).standard_normal(t.size)

    dropped = np.arange(t.size) % 100 == 99                 # one dropout a second
    x = np.zeros(before.nstates)
    y, V = np.zeros(t.size), np.zeros(t.size)
    cost = []
    for k in range(t.size):
        G = before if k < k_change else after
        # the output at this tick, under the voltage held since the last one
        y[k] = (G.C @ x)[0] + G.D[0, 0] * (V[k - 1] if k else 0.0)
        measured = np.nan if dropped[k] else y[k] + noise[k]
        c0 = time.perf_counter()
        V[k] = d.step(measured, r[k])                       # the controller's work at this tick
        cost.append(time.perf_counter() - c0)
        x = G.A @ x + G.B[:, 0] * V[k]                      # the voltage held until the next tick

    y_model = ct.forced_response(ct.sample_system(pc.STRSettings.default(p).reference_model, DT),
                                 t, r).outputs
    err = y - y_model
    late = t >= 15.0
    print(f"RMS error y - G_m r: {100 * np.sqrt(np.mean(err[t < 10] ** 2)) / amp:.2f}% before the "
          f"change, {100 * np.sqrt(np.mean(err[late] ** 2)) / amp:.2f}% from 15 s (of the "
          f"reference amplitude)")
    print(f"V within [{V.min():.3f}, {V.max():.3f}] V (limit 1 V), finite at every sample: "
          f"{bool(np.all(np.isfinite(V)))}, through {int(dropped.sum())} dropouts")
    print(f"DigitalSTR.step: median {1e6 * np.median(cost):.1f} us a call")
    print("final estimates [a1, a2, b1, b2] =", ", ".join(f"{v:.4g}" for v in d.theta))

    fig, ax = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    ax[0].plot(t, 1e3 * y, label="y")
    ax[0].plot(t, 1e3 * y_model, "k--", label="G_m r")
    ax[0].set_ylabel("displacement [mm]")
    ax[1].plot(t, V)
    ax[1].set_ylabel("V [V]")
    ax[1].set_xlabel("time [s]")
    ax[0].legend(fontsize=8)
    for a in ax:
        a.axvline(10.0, color="k", ls=":")
        a.grid(alpha=0.3)
    fig.savefig(OUT / "realtime_digital_str.png", dpi=120)
    plt.close("all")
    print(f"figure written to {OUT}")


if __name__ == "__main__":
    main()
