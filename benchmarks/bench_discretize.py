"""Where the hand-written matrix exponential of :mod:`polyctl.discretize` pays (a benchmark).

Run: ``python benchmarks/bench_discretize.py``.

The sampled engine discretises the linear block of the loop (plant modes + filters, 21 x 21 with 11
modes, augmented by the two inputs) for every parameter level, many levels at once for a drift or
a sweep. :func:`polyctl.discretize.expm` sends one matrix to :func:`scipy.linalg.expm` and a stack to
:func:`polyctl.discretize.taylor_expm`; this benchmark is the evidence for that split. Times are the
minimum over interleaved rounds in one run, so the ratios hold on a shared machine.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.linalg as sla

import polyctl as pc
from polyctl import discretize
from polyctl.sim.sampled import linear_block


def best(fn, rounds=7, repeat=20) -> float:
    out = np.inf
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(repeat):
            fn()
        out = min(out, (time.perf_counter() - t0) / repeat)
    return out


def main():
    p = pc.ActuatorParams.paper()
    st = pc.STRSettings.default(p)
    print(f"{'matrix':>28} {'scipy.linalg.expm':>18} {'taylor_expm':>12} {'scipy/taylor':>13}")
    for n_modes in (11, 40):
        A, B, *_ = linear_block(p, p, n_modes, st)
        n = A.shape[0]
        M = np.zeros((n + 2, n + 2))
        M[:n, :n], M[:n, n:] = A * 1e-2, B * 1e-2
        for stack in (1, 8, 64, 512):
            X = M if stack == 1 else np.repeat(M[None], stack, axis=0) * np.linspace(
                0.5, 1.5, stack)[:, None, None]
            ts = best(lambda X=X: sla.expm(X), repeat=max(1, 40 // stack))
            tt = best(lambda X=X: discretize.taylor_expm(X), repeat=max(1, 40 // stack))
            label = f"{n + 2}x{n + 2}" + (f" x{stack}" if stack > 1 else "")
            print(f"{label:>28} {1e6 * ts:>15.1f} us {1e6 * tt:>9.1f} us {ts / tt:>12.2f}x")


if __name__ == "__main__":
    main()
