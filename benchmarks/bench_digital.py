"""Cost of one ``DigitalSTR.step`` in Python, and of the kernels inside it.

Run: ``python benchmarks/bench_digital.py [n_steps]``. Prints the median and the best of five
repeats, in microseconds per call, for a 1 kHz controller on the Table 1 design:

- ``step``: a valid sample (filters, one ``rls_step``, the law), on the compiled kernel when numba
  is installed and on the NumPy kernels (``backend="numpy"``);
- ``step, saturated``: the same with the voltage at its limit (anti-windup clamp active);
- ``step, dropout``: a NaN sample (prediction, no estimator update);
- the kernels alone, called with the controller's own arrays.
"""

from __future__ import annotations

import statistics
import sys
import time

import numpy as np

import polyctl as pc
from polyctl.regulator import kernels as K
from polyctl.regulator.digital import DigitalSTR


def per_call(fn, n: int, repeats: int = 5) -> tuple[float, float]:
    """``(median, best)`` over ``repeats`` of the mean time [us] of ``n`` calls of ``fn(i)``."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for i in range(n):
            fn(i)
        times.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(times), min(times)


def main(n: int = 20000) -> None:
    p = pc.ActuatorParams.paper()
    rng = np.random.default_rng(0)
    y = (1e-5 * rng.standard_normal(n)).tolist()
    r = (1e-4 * np.sin(0.5 * 1e-3 * np.arange(n))).tolist()

    d = DigitalSTR(p, dt=1e-3)
    d.step(0.0, 0.0)  # compile / load the kernel
    rows = [(f"step ({d.backend})", per_call(lambda i: d.step(y[i], r[i]), n))]
    dn = DigitalSTR(p, dt=1e-3, backend="numpy")
    rows.append(("step (backend='numpy')", per_call(lambda i: dn.step(y[i], r[i]), n)))
    ds = DigitalSTR(p, dt=1e-3, v_limit=1e-3)
    rows.append(("step, saturated", per_call(lambda i: ds.step(y[i], r[i]), n)))
    dd = DigitalSTR(p, dt=1e-3)
    dd.step(0.0, 0.0)
    rows.append(("step, dropout (predict)", per_call(lambda i: dd.step(None, r[i]), n)))
    dh = DigitalSTR(p, dt=1e-3, dropout="hold")
    dh.step(0.0, 0.0)
    rows.append(("step, dropout (hold)", per_call(lambda i: dh.step(float("nan"), r[i]), n)))

    st = d.settings
    th, P = d._theta, d._P
    w = np.array([0.1, 0.2, 0.3, 0.4])
    lo, up = d._lo, d._up
    am, bm = st.model_coefficients
    phi, z = K.regressor(w, 0.3, *st.filter_coefficients)
    rows.append(("kernels.regressor", per_call(lambda i: K.regressor(w, 0.3, 6.0, 9.0), n)))
    rows.append(("kernels.rls_step", per_call(
        lambda i: K.rls_step(th, P, phi, z, 1e-3, st.beta, st.p_max, lo, up, True), n)))
    rows.append(("kernels.control_output", per_call(
        lambda i: K.control_output(0.1, 0.2, 0.3, th, am, bm, lo[2], None), n)))
    rows.append(("kernels.control_derivative", per_call(
        lambda i: K.control_derivative(0.1, 0.2, th, 0.3, am, bm, lo[3]), n)))

    print(f"numpy {np.__version__}, python {sys.version.split()[0]}, {n} calls x 5 repeats")
    print(f"{'what':<28} {'median [us]':>12} {'best [us]':>10}")
    for name, (med, best) in rows:
        print(f"{name:<28} {med:>12.2f} {best:>10.2f}")
    print(f"compiled / NumPy step: {rows[1][1][1] / rows[0][1][1]:.1f}x faster")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20000)
