"""Speed of the lab's plants (mechanics, sensor, delay) on the sampled engine against the digital
engine (a benchmark, not a test).

Run: ``python benchmarks/bench_lab_effects.py`` (a minute or two; ``--quick`` for fewer repeats).

Every row is a ratio of two times measured in this one run (each the minimum over repeats, the
least disturbed), so the ratios hold on a shared machine. Both engines run the same exact loop
(the sampled engine folds the mechanics, the sensor and a delay of whole samples into its linear
block; the digital engine steps the controller once per sample against the plant of
:mod:`polyctl.sim.plants`), the digital one unsupervised so that both run the laws as they are:

* one 30 s run of each lab-effect scenario of :func:`polyctl.sim.studies.lab_effects` with the
  STR and the frozen physical law, digital time over sampled time (compiled backend);
* the same on the ideal plant, to show what each element costs the sampled engine (its linear
  state grows by the element's states, one per sample of delay);
* :func:`polyctl.sim.studies.lab_effects_table` of the four study controllers on every effect,
  digital (supervised, its default) over sampled;
* the agreement of ``y`` in each row (RMS of the difference, % of the reference amplitude).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

import polyctl as pc
from polyctl.sim.studies import lab_effects, lab_effects_table

NAMES = ("ideal", "mode 5 Hz", "sensor 30 ms", "delay 3", "delay 20", "combined")


def best(fn, repeats: int):
    """``(least wall time [s], last result)`` of ``repeats`` calls of ``fn``."""
    t_best, out = math.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        t_best = min(t_best, time.perf_counter() - t0)
    return t_best, out


def main(quick: bool = False) -> None:
    rep = 2 if quick else 5
    effects = {e.name: e.scenario for e in lab_effects(names=NAMES)}
    pc.simulate(effects["ideal"], "str")  # compile / load the caches outside the timings
    pc.simulate(effects["ideal"], "physical_fixed")
    print(f"{'scenario':14s} {'controller':15s} {'sampled ms':>10s} {'digital ms':>10s} "
          f"{'digital/sampled':>15s} {'sampled/ideal':>13s} {'RMS diff %':>10s}")
    ideal_t = {}
    for name in NAMES:
        sc = effects[name]
        for c in ("str", "physical_fixed"):
            ts, s = best(lambda sc=sc, c=c: pc.simulate(sc, c), rep)
            td, d = best(lambda sc=sc, c=c: pc.simulate(sc, c, engine="digital", supervisor=False),
                         max(1, rep // 2))
            if name == "ideal":
                ideal_t[c] = ts
            diff = 100 * np.sqrt(np.mean((s.y - d.y) ** 2)) / sc.reference_amplitude
            print(f"{name:14s} {c:15s} {1e3 * ts:10.2f} {1e3 * td:10.1f} {td / ts:15.0f} "
                  f"{ts / ideal_t[c]:13.2f} {diff:10.1e}")
    t_end = 16.0 if quick else 30.0
    ts, _ = best(lambda: lab_effects_table(t_end=t_end, engine="sampled"), 1)
    td, _ = best(lambda: lab_effects_table(t_end=t_end), 1)
    print(f"\nlab_effects_table (4 controllers x 14 effects, {t_end:g} s): sampled {ts:.2f} s, "
          f"digital {td:.2f} s, digital/sampled {td / ts:.1f}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats, a shorter table")
    main(ap.parse_args().quick)
