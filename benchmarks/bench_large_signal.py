"""Speed of the large-signal plant's integration (a benchmark, not a test).

Run: ``python benchmarks/bench_large_signal.py`` (about a minute; ``--quick`` for fewer samples).

Every row is a ratio of two times measured in this one run (each the least over repeats), so the
ratios hold on a shared machine:

* one sample of :class:`polyctl.sim.plants.LargeSignalPlant` (the illustrative actuator, its 13
  modes, with a 5 Hz bender mode and a 30 ms sensor or without): the compiled Dormand-Prince pair
  against the same source as plain Python and against :func:`scipy.integrate.solve_ivp` (LSODA,
  the same tolerances) on the model's right-hand side, and the largest difference of the
  displacements from an LSODA integration at 1e-12 (relative to the stroke);
* a 30 s run of :func:`polyctl.scenarios.large_stroke` with the STR on the sampled engine
  against the same scenario on the small-signal plant (its batched loop).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from scipy.integrate import solve_ivp

import polyctl as pc
from polyctl.sim.plants import ExtraDynamics, LargeSignalPlant
from polyctl.sim.studies import bender_mode, sensor_lag


def best(fn, repeats: int):
    """``(least wall time [s], last result)`` of ``repeats`` calls of ``fn``."""
    t_best, out = math.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        t_best = min(t_best, time.perf_counter() - t0)
    return t_best, out


def _run(G, V):
    x, y = G.start(), []
    for k, v in enumerate(V):
        x = G.advance(x, v, k)
        y.append(G.output(x, k + 1))
    return np.array(y)


def _lsoda(G, V, rtol, atol):
    """The same plant's state equation integrated by LSODA over each sample."""
    def f(t, x, v):
        return G.derivative(x, v)

    x, y = G.start(), []
    for v in V:
        x = solve_ivp(f, (0.0, G.dt), x, method="LSODA", rtol=rtol, atol=atol, args=(v,)).y[:, -1]
        y.append(G.output(x, 0))
    return np.array(y)


def main(quick: bool = False) -> None:
    big = pc.model.LargeSignalActuator.illustrative(pc.ActuatorParams.paper())
    dt = 0.01
    n = 100 if quick else 300
    t = np.arange(n) * dt
    V = 0.8 * np.sin(2 * np.pi * 0.5 * t) + 0.2 * np.sign(np.sin(2 * np.pi * 2.0 * t))
    print(f"{'plant':22s} {'compiled us':>11s} {'python/compiled':>15s} {'LSODA/compiled':>14s} "
          f"{'err/stroke':>10s}")
    for label, extra in (("actuator", None),
                         ("+ 5 Hz mode, 30 ms", ExtraDynamics(bender_mode(5.0), sensor_lag(0.03)))):
        G = {b: LargeSignalPlant(big, dt, extra=extra, backend=b) for b in ("numba", "numpy")}
        _run(G["numba"], V[:2])  # compile / load the cache outside the timing
        m = max(10, n // 10)
        tc, yc = best(lambda G=G: _run(G["numba"], V), 3)
        tp, _ = best(lambda G=G, m=m: _run(G["numpy"], V[:m]), 1)
        tl, _ = best(lambda G=G, m=m: _lsoda(G["numba"], V[:m], 1e-9, 1e-9), 1)
        ref = _lsoda(G["numba"], V, 1e-12, 1e-14)
        err = float(np.max(np.abs(yc - ref)) / np.max(np.abs(ref)))
        per = tc / n
        print(f"{label:22s} {per * 1e6:11.1f} {tp / m / per:15.0f} {tl / m / per:14.0f} "
              f"{err:10.1e}")
    sc = pc.scenarios.large_stroke(t_end=30.0)
    small = pc.scenarios.large_stroke(t_end=30.0, small_signal=True)
    pc.simulate(sc, "str", engine="sampled")
    pc.simulate(small, "str", engine="sampled")
    tb, _ = best(lambda: pc.simulate(sc, "str", engine="sampled"), 3)
    ts, _ = best(lambda: pc.simulate(small, "str", engine="sampled"), 3)
    print(f"\n30 s large stroke, STR, sampled engine: {tb:.2f} s on the large-signal plant, "
          f"{tb / ts:.1f}x the small-signal plant's run")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer samples")
    main(ap.parse_args().quick)
