"""Speed and agreement of the closed-loop engines (a benchmark, not a test).

Run: ``python benchmarks/bench_engines.py`` (a few minutes; ``--quick`` for a smoke run).

Everything is measured in one run, so that the ratios hold on a shared, busy machine: each time is
the minimum over a few repeats (the least disturbed one). Rows:

* ``sampled``: ``polyctl.simulate(scenario)``, the default engine (:mod:`polyctl.sim.sampled`),
  compiled with numba when installed, and its NumPy reference loop (``backend="numpy"``);
* ``interconnect``: ``polyctl.simulate(scenario, engine="interconnect")``;
* ``stock BDF``: a hand-written python-control loop, the blocks of :mod:`polyctl.blocks` and
  :func:`polyctl.scheduled_plant` joined with ``ct.interconnect`` and integrated by
  ``ct.input_output_response`` with ``solve_ivp_method="BDF"``: what a python-control user writes;
* ``stock RK45``: the same with python-control's default solver, on a shorter horizon (the time for
  the full horizon is extrapolated linearly and labelled so).

Then: the RMS difference of ``y`` between the engines in % of the reference amplitude, time
against the number of plant modes, against the number of scenarios in one batch (both backends),
a sweep of 1,000 scenarios with different parameters, and the start-up of a fresh process with an
empty and a filled numba cache.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time

import control as ct
import numpy as np

import polyctl as pc
from polyctl.regulator import blocks
from polyctl.sim.sampled import simulate_batch
from polyctl.sim.schedules import LinearDrift


def best_of(fns: dict, rounds: int) -> tuple[dict, dict]:
    """Minimum wall time [s] of each of ``fns`` over ``rounds`` rounds, and the last results.

    The rounds interleave the functions, so that a burst of load on a shared machine hits all of
    them alike instead of one; ``fns`` values are ``(fn, repeats per round)``.
    """
    best = {k: float("inf") for k in fns}
    out = {}
    for _ in range(rounds):
        for k, (fn, reps) in fns.items():
            for _ in range(reps):
                t0 = time.perf_counter()
                out[k] = fn()
                best[k] = min(best[k], time.perf_counter() - t0)
    return best, out


def stock_loop(sc: pc.Scenario, method: str = "BDF", t_end: float | None = None) -> np.ndarray:
    """The STR loop written by hand with python-control; returns ``y`` on the ``sc.dt`` grid."""
    st = sc.str_settings
    syslist = [pc.scheduled_plant(sc.params, sc.schedule, sc.plant_modes, name="plant"),
               blocks.sensor_block(st), blocks.reference_block(st), blocks.estimator_block(st),
               blocks.controller_block(st, "str")]
    loop = ct.interconnect(syslist, inplist=["r", "noise"], inputs=["r", "noise"],
                           outlist=["plant.y", "reference_model.y_model", "controller.V",
                                    "controller.V_cmd", "estimator.e"],
                           outputs=["y", "y_model", "V", "V_cmd", "e"],
                           ignore_outputs=["plant.I"])
    t = np.arange(0.0, (t_end or sc.t_end) + 0.5 * sc.dt, sc.dt)
    x0 = np.zeros(loop.nstates)
    start = loop.state_labels.index("estimator_wy0")
    x0[start:start + 18] = blocks.estimator_initial_state(st)
    u = np.vstack([sc.reference_samples(t), np.zeros_like(t)])
    kw = {} if method == "RK45" else {"solve_ivp_method": method}
    resp = ct.input_output_response(loop, t, u, x0, solve_ivp_kwargs={"rtol": 1e-6, "atol": 1e-8},
                                    **kw)
    return resp.outputs[0]


def flops_per_sample(sc: pc.Scenario) -> int:
    """Floating-point operations of one sample of the sampled loop (multiply-adds count 2)."""
    st = sc.str_settings
    nl = sc.plant_modes + 1 + (1 if np.isfinite(st.lowpass_cutoff) else 0) + 4
    state = 2 * nl * (nl + 2)          # M @ [x, V, noise]
    outputs = 2 * 2 * (nl + 2)         # C @ s
    rls = 8 + 8 + 32 + 8 + 16 + 48 + 10  # e, m2, P phi, den, update, P update, trace and clip
    law = 30                            # output, exact state step, limit
    return state + outputs + rls + law


def start_up(cache_dir: str) -> float:
    """Seconds of a fresh process from import to the first sampled run, numba cache in
    ``cache_dir`` (empty: the run compiles)."""
    code = ("import time; t0 = time.perf_counter(); import polyctl as pc; "
            "pc.simulate(pc.scenarios.paper()); print(time.perf_counter() - t0)")
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True)
    return float(out.stdout.strip().splitlines()[-1])


def rms_rel(a, b, amp) -> float:
    return 100.0 * float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2))) / amp


def main(quick: bool = False):
    R = 1 if quick else 3        # repeats of a fast run per round
    RS = 1 if quick else 3       # rounds (each slow run once per round)
    sc = pc.scenarios.paper(t_end=10.0, change_at=4.0) if quick else pc.scenarios.paper()
    amp = sc.reference_amplitude
    short = 1.0 if quick else 3.0
    print(f"polyctl {pc.__version__}, python-control {ct.__version__}, numpy {np.__version__}, "
          f"python {platform.python_version()}")
    print(f"scenario {sc.name!r}: {sc.t_end:g} s, dt = {1e3 * sc.dt:g} ms, "
          f"{sc.plant_modes} plant modes, STR\n")

    pc.simulate(sc)  # warm the caches (settings, mode count, linear-block family)
    pc.simulate(sc, backend="numpy")
    t, res = best_of({"sampled": (lambda: pc.simulate(sc), R),
                      "numpy": (lambda: pc.simulate(sc, backend="numpy"), 1),
                      "interconnect": (lambda: pc.simulate(sc, engine="interconnect"), 1),
                      "bdf": (lambda: stock_loop(sc, "BDF"), 1),
                      "bdf_short": (lambda: stock_loop(sc, "BDF", short), 1)}, RS)
    t_s, t_i, t_b, t_bs = t["sampled"], t["interconnect"], t["bdf"], t["bdf_short"]
    t_np = t["numpy"]
    r_s, r_i, y_b = res["sampled"], res["interconnect"], res["bdf"]
    t_rk = best_of({"rk45": (lambda: stock_loop(sc, "RK45", short), 1)}, 1)[0]["rk45"]
    scale = sc.t_end / short

    print("1. One run of the paper scenario")
    print(f"{'engine':<34} {'horizon':>8} {'time [s]':>10} {'stock BDF / this':>17}")
    backend = pc.compiled.resolve_backend(None)
    rows = [(f"sampled (default, {backend})", sc.t_end, t_s),
            ("sampled, backend='numpy'", sc.t_end, t_np),
            ("interconnect (BDF)", sc.t_end, t_i),
            ("stock python-control, BDF", sc.t_end, t_b),
            ("stock python-control, BDF", short, t_bs),
            ("stock python-control, RK45", short, t_rk),
            (f"  RK45 extrapolated x{scale:g}", sc.t_end, t_rk * scale)]
    for name, hor, tt in rows:
        ratio = t_b / tt if hor == sc.t_end else t_bs / tt
        print(f"{name:<34} {hor:>7g}s {tt:>10.4f} {ratio:>16.2f}x")
    print(f"sampled is {t_b / t_s:.1f}x faster than the stock BDF loop, "
          f"{t_i / t_s:.1f}x faster than engine='interconnect'; "
          f"RK45 is {t_rk / t_bs:.1f}x slower than BDF on {short:g} s")
    n_samples = round(sc.t_end / sc.dt)
    flops = flops_per_sample(sc)
    print(f"sampled: {1e6 * t_s / n_samples:.2f} us per sample end to end ({backend}; NumPy loop "
          f"{1e6 * t_np / n_samples:.1f} us, {t_np / t_s:.0f}x slower)")
    print(f"flop count per sample: {flops} (state update, outputs, estimator, law); at 1-4 GFLOP/s "
          f"of scalar code the limit is {flops / 4e3:.2f}-{flops / 1e3:.2f} us per sample, "
          f"{n_samples * flops / 4e6:.1f}-{n_samples * flops / 1e6:.1f} ms per run; measured "
          f"{t_s / (n_samples * flops / 4e9):.1f}x the 4 GFLOP/s limit\n")

    print("2. Agreement: RMS of y difference, % of the reference amplitude")
    print(f"   sampled vs interconnect  (paper, str): {rms_rel(r_s.y, r_i.y, amp):.4f}%")
    print(f"   stock BDF vs interconnect (paper, str): {rms_rel(y_b, r_i.y, amp):.2e}%")
    p = pc.ActuatorParams.paper()
    drift = pc.Scenario(params=p, t_end=10.0 if quick else 20.0, name="drift",
                        schedule=LinearDrift(p, 2.0, 10.0 if quick else 18.0, R=1.5, C=0.7,
                                             Cm=0.8, D=0.7))
    for case in (sc, drift):
        for c in ("str", "fixed", "oracle") if not quick else ("str", "fixed"):
            if case is sc and c == "str":
                continue
            a = pc.simulate(case, c)
            b = pc.simulate(case, c, engine="interconnect")
            print(f"   sampled vs interconnect  ({case.name}, {c}): "
                  f"{rms_rel(a.y, b.y, case.reference_amplitude):.4f}%")
    print("   sampled at other sample times vs interconnect (paper, str):")
    for dt in (0.02, 0.01, 0.005, 0.002):
        a = pc.simulate(sc.replace(dt=dt))
        step = int(round(sc.dt / dt)) if dt < sc.dt else 1
        ref = r_i.y if dt <= sc.dt else r_i.y[::int(round(dt / sc.dt))]
        print(f"     dt = {1e3 * dt:4g} ms: {rms_rel(a.y[::step][:ref.size], ref, amp):.4f}%")
    print()

    print("3. Time against the number of plant modes (same horizon, stock BDF once per count)")
    modes = (5, 11, 20) if quick else (5, 11, 20, 40, 80)
    print(f"{'modes':>6} {'sampled [s]':>12} {'stock BDF [s]':>14} {'stock BDF / sampled':>20}")
    for n in modes:
        scn = sc.replace(n_modes=n)
        pc.simulate(scn)
        tn = best_of({"s": (lambda scn=scn: pc.simulate(scn), R),
                      "b": (lambda scn=scn: stock_loop(scn, "BDF"), 1)}, 1)[0]
        print(f"{n:>6} {tn['s']:>12.4f} {tn['b']:>14.3f} {tn['b'] / tn['s']:>19.1f}x")
    print()

    print("4. Time against the number of scenarios in one batch (simulate_batch, STR)")
    sizes = (1, 8, 64) if quick else (1, 8, 64, 256, 1000)
    print(f"{'batch':>6} {'backend':>8} {'time [s]':>10} {'per scenario [ms]':>18} "
          f"{'stock BDF / this':>17}")
    batches = {B: [sc.replace(schedule=pc.schedules.StepChange(p, at=sc.change_times[0], D=f))
                   for f in np.linspace(0.6, 1.0, B)] for B in sizes}
    for be in ("numba", "numpy") if pc.compiled.AVAILABLE else ("numpy",):
        simulate_batch(batches[sizes[1]], backend=be)
        for B in sizes:
            if be == "numpy" and B > 64:  # the plain-Python run: one scenario after the other,
                continue                   # so larger batches cost B single runs
            tb = best_of({B: (lambda scs=batches[B], be=be: simulate_batch(scs, backend=be), 1)},
                         1 if B >= 256 else 3)[0][B]
            print(f"{B:>6} {be:>8} {tb:>10.3f} {1e3 * tb / B:>18.3f} {t_b / (tb / B):>16.0f}x")
    print()

    print("5. A sweep of scenarios with different parameters (pc.sweep, in process, STR)")
    rng = np.random.default_rng(0)
    n_sweep = 64 if quick else 1000

    def draws(n):
        out = []
        for i, (fd, fr, fc) in enumerate(np.exp(0.2 * rng.standard_normal((n, 3)))):
            q = p.scaled(D=fd, R=fr, C=fc)
            out.append(pc.Scenario(params=q, t_end=sc.t_end, name=f"draw {i}",
                                   schedule=pc.schedules.StepChange(q, at=10.0, D=0.8)))
        return out

    pc.sweep(draws(8), progress=False)
    scs = draws(n_sweep)  # new parameters: no cache helps
    t0 = time.perf_counter()
    pc.sweep(scs, progress=False, keep=pc.sim.sweeps.metrics_only)
    ts = time.perf_counter() - t0
    print(f"{n_sweep} scenarios: {ts:.2f} s ({1e3 * ts / n_sweep:.2f} ms each, setup included)\n")

    print("6. Start-up of a fresh process (import + first paper run)")
    with tempfile.TemporaryDirectory() as d:
        cold = start_up(d)
        warm = start_up(d)
    print(f"   empty numba cache (compiles): {cold:.1f} s; cached: {warm:.1f} s")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short horizons, fewer cases")
    main(ap.parse_args().quick)
