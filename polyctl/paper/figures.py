"""The paper's figures: functions that return data, and separate functions that draw it.

- Fig. 5: the self-tuning regulator on the nominal plant and with D dropping 20% at t = 10 s.
- Fig. 6: STR against the fixed model-following controller (and the oracle redesign) on both.
- Bode and step comparison of the reduced models against the exact model
  (:mod:`polyctl.analysis`).

:func:`reproduce` writes all of them and ``metrics.json``; it is what ``polyctl reproduce`` runs.
"""

from __future__ import annotations

import json
import math
import os
import time

import numpy as np

from .._validate import check_float
from ..model.analysis import (
    bode_comparison_plot,
    bode_comparison_response,
    step_comparison_plot,
    step_comparison_response,
)
from ..model.params import ActuatorParams
from ..model.reduction import error_report, error_table
from ..sim import scenarios
from ..sim.simulation import simulate

__all__ = ["fig5_data", "fig5_plot", "fig6_data", "fig6_plot", "reproduce", "metrics_table"]

#: Shortest horizon [s] for which the paper comparison has an "after" window.
MIN_T_END = 15.0

_MM = 1e3
_UM = 1e6


def fig5_data(t_end: float = 30.0, engine: str | None = None) -> dict:
    """STR runs: ``{"nominal": SimulationResult, "changed": SimulationResult}`` (paper scenario)."""
    return {
        "nominal": simulate(scenarios.paper_nominal(t_end=t_end), "str", engine=engine),
        "changed": simulate(scenarios.paper(t_end=t_end), "str", engine=engine),
    }


def fig5_plot(data: dict):
    """Output, tracking error and estimates of the STR, nominal and with the D change."""
    import matplotlib.pyplot as plt

    nom, chg = data["nominal"], data["changed"]
    fig, ax = plt.subplots(3, 1, sharex=True, figsize=(8, 8.5))
    ax[0].plot(chg.time, _MM * chg.r, color="0.6", lw=1, label="reference r")
    ax[0].plot(chg.time, _MM * chg.y_model, "k", lw=2, label="reference model $G_m r$")
    ax[0].plot(nom.time, _MM * nom.y, "C0--", lw=1.3, label="STR, nominal plant")
    ax[0].plot(chg.time, _MM * chg.y, "C3", lw=1.3, label="STR, D x 0.8 from t = 10 s")
    ax[0].set_ylabel("tip displacement [mm]")
    ax[0].legend(fontsize=8, loc="upper right", ncol=2)
    ax[1].plot(nom.time, _UM * nom.error, "C0--", lw=1.2, label="nominal")
    ax[1].plot(chg.time, _UM * chg.error, "C3", lw=1.2, label="D change")
    ax[1].set_ylabel("$y - G_m r$ [um]")
    ax[1].legend(fontsize=8)
    for tc in chg.scenario.change_times:
        for a in ax:
            a.axvline(tc, color="k", ls=":", lw=1)
    names = ("$\\hat a_1$", "$\\hat a_2$", "$\\hat b_1$", "$\\hat b_2$")
    th0 = chg.theta[:, :1]
    for i, n in enumerate(names):
        ax[2].plot(chg.time, chg.theta[i] / th0[i], f"C{i}", lw=1.3, label=f"{n} (D change)")
        ax[2].plot(nom.time, nom.theta[i] / th0[i], f"C{i}--", lw=0.8)
    ax[2].set_ylabel("estimate / initial")
    ax[2].set_xlabel("time [s]")
    ax[2].legend(fontsize=8, ncol=4)
    for a in ax:
        a.grid(True, alpha=0.3)
    ax[0].set_title("Fig. 5: self-tuning regulator, nominal and with a 20% drop of D")
    fig.tight_layout()
    return fig


def fig6_data(t_end: float = 30.0, engine: str | None = None,
              controllers=("str", "fixed", "oracle")) -> dict:
    """``{(case, controller): SimulationResult}`` for case in ("nominal", "changed")."""
    out = {}
    for case, sc in (("nominal", scenarios.paper_nominal(t_end=t_end)),
                     ("changed", scenarios.paper(t_end=t_end))):
        for c in controllers:
            out[(case, c)] = simulate(sc, c, engine=engine)
    return out


def fig6_plot(data: dict):
    """STR against the fixed model-following controller: outputs and errors, both cases."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, sharex=True, figsize=(11, 7))
    styles = {"str": ("C3", "-", "STR"), "fixed": ("C0", "--", "fixed model following"),
              "oracle": ("C2", ":", "oracle redesign")}
    for j, case in enumerate(("nominal", "changed")):
        ref = None
        for (cs, c), res in data.items():
            if cs != case:
                continue
            ref = res
            col, ls, lab = styles.get(c, ("C4", "-", c))
            ax[0, j].plot(res.time, _MM * res.y, color=col, ls=ls, lw=1.3, label=lab)
            ax[1, j].plot(res.time, _UM * res.error, color=col, ls=ls, lw=1.3,
                          label=f"{lab}: RMS {_UM * res.metrics['rms_err_all']:.2f} um")
        ax[0, j].plot(ref.time, _MM * ref.y_model, "k", lw=2, alpha=0.5, label="$G_m r$")
        for tc in ref.scenario.change_times:
            ax[0, j].axvline(tc, color="k", ls=":", lw=1)
            ax[1, j].axvline(tc, color="k", ls=":", lw=1)
        ax[0, j].set_title("nominal plant" if case == "nominal" else "D x 0.8 from t = 10 s")
        ax[1, j].set_xlabel("time [s]")
        ax[0, j].legend(fontsize=8)
        ax[1, j].legend(fontsize=8)
    ax[0, 0].set_ylabel("tip displacement [mm]")
    ax[1, 0].set_ylabel("$y - G_m r$ [um]")
    for a in ax.ravel():
        a.grid(True, alpha=0.3)
    fig.suptitle("Fig. 6: self-tuning regulator against the fixed model-following controller")
    fig.tight_layout()
    return fig


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if not math.isfinite(float(x)) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    return x


def window_rms(res, t_start: float, t_stop: float = math.inf) -> float:
    """RMS of the tracking error ``y - G_m r`` [m] over ``t_start <= t < t_stop`` [s]."""
    sel = (res.time >= t_start) & (res.time < t_stop)
    return float(np.sqrt(np.mean(res.error[sel] ** 2)))


def metrics_table(runs: dict, change_at: float = 10.0, settle: float = 5.0) -> str:
    """Plain-text table of :func:`fig6_data` output: RMS errors before the change time and from
    ``settle`` s after it, the same windows for the nominal runs, relative to the reference
    amplitude."""
    head = (f"{'case':<9}{'controller':<11}{'RMS t<' + format(change_at, 'g') + 's':>13}"
            f"{'RMS t>=' + format(change_at + settle, 'g') + 's':>14}{'max |V|':>10}")
    lines = [head, "-" * len(head)]
    for (case, c), res in runs.items():
        amp = res.scenario.reference_amplitude
        before = window_rms(res, 0.0, change_at) / amp
        after = window_rms(res, change_at + settle) / amp
        lines.append(f"{case:<9}{c:<11}{100 * before:>12.2f}%{100 * after:>13.2f}%"
                     f"{res.metrics['max_abs_V']:>9.3f}V")
    lines.append("errors relative to the reference amplitude "
                 f"({1e6 * amp:.0f} um); 'changed': D x 0.8 from t = {change_at:g} s")
    return "\n".join(lines)


def reproduce(out_dir: str = "out", t_end: float = 30.0, engine: str | None = None,
              dpi: int = 120, verbose: bool = True) -> dict:
    """Write fig5.png, fig6.png, bode_full_vs_reduced.png, step_full_vs_reduced.png, metrics.json.

    Returns the metrics dict written to ``metrics.json``.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    t_end = check_float(t_end, "t_end", "s", positive=True)
    if t_end <= MIN_T_END:
        raise ValueError(f"t_end={t_end!r} s must exceed {MIN_T_END:g} s: the change at 10 s plus "
                         f"5 s of settling before the 'after' window starts")
    os.makedirs(out_dir, exist_ok=True)
    t0 = time.perf_counter()
    p = ActuatorParams.paper()

    def say(msg):
        if verbose:
            print(msg, flush=True)

    say("model reduction: errors against the exact model over 0.01-100 rad/s")
    red = error_report(p)
    say(error_table(red))
    fig = bode_comparison_plot(bode_comparison_response(p))
    fig.savefig(os.path.join(out_dir, "bode_full_vs_reduced.png"), dpi=dpi)
    plt.close(fig)
    fig = step_comparison_plot(step_comparison_response(p))
    fig.savefig(os.path.join(out_dir, "step_full_vs_reduced.png"), dpi=dpi)
    plt.close(fig)

    say(f"\nclosed loop: paper scenario, {t_end:g} s, engine {engine or 'sampled'}")
    runs = fig6_data(t_end=t_end, engine=engine)
    f5 = {"nominal": runs[("nominal", "str")], "changed": runs[("changed", "str")]}
    fig = fig5_plot(f5)
    fig.savefig(os.path.join(out_dir, "fig5.png"), dpi=dpi)
    plt.close(fig)
    fig = fig6_plot(runs)
    fig.savefig(os.path.join(out_dir, "fig6.png"), dpi=dpi)
    plt.close(fig)
    say(metrics_table(runs))

    s, f = runs[("changed", "str")].metrics, runs[("changed", "fixed")].metrics
    o = runs[("changed", "oracle")].metrics
    comparison = {
        "fixed_nominal_rms_after_window_rel": window_rms(runs[("nominal", "fixed")], 15.0)
        / runs[("nominal", "fixed")].scenario.reference_amplitude,
        "str_nominal_rms_after_window_rel": window_rms(runs[("nominal", "str")], 15.0)
        / runs[("nominal", "str")].scenario.reference_amplitude,
        "str_over_fixed_rms_after": s["rms_err_after"] / f["rms_err_after"],
        "str_over_oracle_rms_after": s["rms_err_after"] / o["rms_err_after"],
        "str_over_fixed_rms_before": s["rms_err_before"] / f["rms_err_before"],
        "str_rms_after_below_5pct": bool(s["rms_err_after_rel"] < 0.05),
        "str_at_most_half_of_fixed_after": bool(s["rms_err_after"] <= 0.5 * f["rms_err_after"]),
        "estimates_within_bounds": bool(s["theta_within_bounds"] == 1.0),
    }
    say("\nSTR / fixed, RMS error from 15 s: {:.3f}; STR / oracle: {:.3f}; "
        "STR / fixed before the change: {:.3f}".format(
            comparison["str_over_fixed_rms_after"], comparison["str_over_oracle_rms_after"],
            comparison["str_over_fixed_rms_before"]))
    out = {
        "params": p.as_dict(),
        "reduction_errors": red,
        "closed_loop": {f"{case}/{c}": res.metrics for (case, c), res in runs.items()},
        "comparison": comparison,
        "t_end": t_end,
        "engine": engine or "sampled",
        "wall_time_s": time.perf_counter() - t0,
    }
    with open(os.path.join(out_dir, "metrics.json"), "w") as fh:
        json.dump(_jsonable(out), fh, indent=2)
    say(f"\nwrote fig5.png, fig6.png, bode_full_vs_reduced.png, step_full_vs_reduced.png, "
        f"metrics.json to {out_dir} in {out['wall_time_s']:.1f} s")
    return out
