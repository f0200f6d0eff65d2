"""Command line: ``polyctl reproduce``, ``bode``, ``simulate``, ``identify``,
``identify-impedance`` and ``params``.

Each job is a thin layer over library calls: it checks its arguments (argparse errors name the
argument and exit with status 2), prints a first line before any heavy work, shows progress on
anything that takes more than a few seconds, and writes its figures and numbers (JSON, CSV) into
``--out``.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import functools
import json
import math
import os
import sys
import threading
import time

import numpy as np
from tqdm import tqdm

import polyctl

from . import codegen
from .identify import fit_impedance, fit_step_response
from .model import analysis
from .model.params import ActuatorParams
from .model.reduction import REDUCTION_METHODS, error_report, error_table
from .paper import figures
from .paper.figures import reproduce
from .plotting import bode_comparison_plot, controllers_plot, step_comparison_plot
from .regulator.settings import STRSettings
from .sim import engines, loops
from .sim.scenario import Scenario
from .sim.schedules import Steps
from .sim.simulation import simulate

__all__ = ["main", "cli_words"]

#: Seconds a job runs before its progress bar appears.
PROGRESS_DELAY = 2.0

# -- argument types ---------------------------------------------------------------------------


def _horizon(text: str) -> float:
    try:
        v = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from exc
    if not v > 15.0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite duration > 15 [s] (the change at 10 s "
                                         f"plus 5 s of settling), got {text!r}")
    return v


def _number(text: str, what: str, unit: str, positive: bool = True) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what} [{unit}], got {text!r}") from None
    if not math.isfinite(v) or (v <= 0 if positive else v < 0):
        sign = "> 0" if positive else ">= 0"
        raise argparse.ArgumentTypeError(f"expected a finite {what} {sign} [{unit}], got {text!r}")
    return v


def _positive(what: str, unit: str):
    f = functools.partial(_number, what=what, unit=unit, positive=True)
    f.__name__ = what  # argparse names the type in its messages
    return f


def _nonnegative(what: str, unit: str):
    f = functools.partial(_number, what=what, unit=unit, positive=False)
    f.__name__ = what
    return f


def _factors(text: str) -> dict:
    """``"D=0.8"`` or ``"D=0.8,R=1.5"`` -> ``{"D": 0.8, "R": 1.5}``: factors of parameters."""
    fields = ActuatorParams.__dataclass_fields__
    out = {}
    for item in text.split(","):
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or name not in fields:
            raise argparse.ArgumentTypeError(
                f"expected NAME=FACTOR[,NAME=FACTOR...] with NAME one of {list(fields)}, got "
                f"{text!r}")
        out[name] = _number(value, f"factor of {name}", "1")
    return out


def _change(text: str) -> tuple:
    """``"D=0.8@10"`` -> ``(10.0, {"D": 0.8})``: factors from a time on."""
    factors, sep, at = text.rpartition("@")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected NAME=FACTOR[,NAME=FACTOR...]@TIME, e.g. "
                                         f"D=0.8@10, got {text!r}")
    return _number(at, "change time", "s", positive=False), _factors(factors)


def _merged(groups) -> dict:
    out = {}
    for g in groups or ():
        out.update(g)
    return out


# -- output and progress ----------------------------------------------------------------------


class _Say:
    """Prints unless quiet, flushing every line."""

    def __init__(self, quiet: bool = False):
        self.quiet = quiet

    def __call__(self, msg: str = "", end: str = "\n"):
        if not self.quiet:
            print(msg, end=end, flush=True)


def _is_terminal(stream) -> bool:
    """Whether ``stream`` is an interactive terminal (a pipe, a file, a CI log or Jupyter's
    captured output is not)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


@contextlib.contextmanager
def _elapsed(desc: str, quiet: bool = False, delay: float = PROGRESS_DELAY):
    """Show the elapsed time of work without progress of its own, once it has taken ``delay``
    seconds: a tqdm line rewritten in place on a terminal; elsewhere (a pipe, a log file, CI) one
    plain line, without ``\\r``, when the work is done."""
    if quiet:
        yield
        return
    if not _is_terminal(sys.stderr):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            took = time.perf_counter() - t0
            if took >= delay:
                print(f"{desc}: {took:.0f} s", file=sys.stderr, flush=True)
        return
    done = threading.Event()

    def tick():
        if done.wait(delay):
            return
        with tqdm(desc=desc, initial=delay, unit="s", bar_format="{desc}: {n:.0f} s",
                  file=sys.stderr) as bar:
            while not done.wait(0.5):
                bar.update(0.5)

    worker = threading.Thread(target=tick, daemon=True)
    worker.start()
    try:
        yield
    finally:
        done.set()
        worker.join()


def _samples_progress(desc: str, quiet: bool):
    """The sampled engine's ``progress`` option: a tqdm bar over the samples, shown after
    :data:`PROGRESS_DELAY` seconds, on a terminal only (None elsewhere: the caller then falls
    back to :func:`_elapsed`'s plain line)."""
    if quiet or not _is_terminal(sys.stderr):
        return None
    return functools.partial(tqdm, desc=desc, unit="sample", delay=PROGRESS_DELAY,
                             mininterval=0.5, file=sys.stderr)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(float(x)) else None
    return x


def _write_json(path: str, data) -> None:
    with open(path, "w") as fh:
        json.dump(_jsonable(data), fh, indent=2)
        fh.write("\n")


def _save(cplt, path: str, dpi: int) -> None:
    import matplotlib.pyplot as plt

    cplt.figure.savefig(path, dpi=dpi)
    plt.close(cplt.figure)


def _use_agg() -> None:
    import matplotlib

    matplotlib.use("Agg", force=False)


# -- jobs -------------------------------------------------------------------------------------


@contextlib.contextmanager
def _reported_runs(say: _Say):
    """Print one line per closed-loop run of :func:`polyctl.paper.figures.reproduce`."""
    inner = figures.simulate
    total = figures.REPRODUCE_RUNS
    count = iter(range(1, 10 ** 9))

    def simulate(scenario, controller="str", engine=None, **options):
        t0 = time.perf_counter()
        say(f"  run {next(count)}/{total}: {scenario.name}, {controller} ...", end="")
        res = inner(scenario, controller, engine=engine, **options)
        say(f" {time.perf_counter() - t0:.1f} s")
        return res

    figures.simulate = simulate
    try:
        yield
    finally:
        figures.simulate = inner


def _reproduce(args, parser) -> int:
    with _reported_runs(_Say(args.quiet)):
        reproduce(args.out, t_end=args.t_end, engine=args.engine, verbose=not args.quiet)
    return 0


def _params(args, parser) -> int:
    say = _Say(args.quiet)
    p = ActuatorParams.paper()
    say(p.describe())
    say(f"DC gain Cm C (1 + h/delta) = {p.dc_gain:.4g} m/V")
    say(f"diffusion poles p0, p1 = {p.diffusion_pole(0):.4g}, {p.diffusion_pole(1):.4g} rad/s")
    os.makedirs(args.out, exist_ok=True)
    _write_json(os.path.join(args.out, "params.json"), {
        "params": p.as_dict(), "dc_gain_m_per_V": p.dc_gain,
        "diffusion_poles_rad_s": [p.diffusion_pole(0), p.diffusion_pole(1)]})
    say(f"wrote params.json to {args.out}")
    return 0


def _scaled_params(args, parser) -> ActuatorParams:
    scale = _merged(args.scale)
    try:
        return ActuatorParams.paper().scaled(**scale)
    except ValueError as exc:
        parser.error(f"argument --scale: {exc}")


def _describe_scale(scale: dict) -> str:
    return ", ".join(f"{k} x {v:g}" for k, v in scale.items()) or "Table 1"


def _bode(args, parser) -> int:

    say = _Say(args.quiet)
    p = _scaled_params(args, parser)
    scale = _merged(args.scale)
    say(f"bode: exact against reduced models, {_describe_scale(scale)} -> {args.out}")
    _use_agg()
    os.makedirs(args.out, exist_ok=True)
    with _elapsed("bode", args.quiet):
        rows = error_report(p)
        models = analysis.default_models(p, args.methods)
        _save(bode_comparison_plot(analysis.bode_comparison_response(p, models)),
              os.path.join(args.out, "bode_full_vs_reduced.png"), args.dpi)
        _save(step_comparison_plot(analysis.step_comparison_response(p, models, t_end=args.t_end)),
              os.path.join(args.out, "step_full_vs_reduced.png"), args.dpi)
    say(error_table(rows))
    with open(os.path.join(args.out, "errors.csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    _write_json(os.path.join(args.out, "errors.json"),
                {"params": p.as_dict(), "scale": scale, "band_rad_s": [1e-2, 1e2], "errors": rows})
    say(f"wrote bode_full_vs_reduced.png, step_full_vs_reduced.png, errors.csv, errors.json to "
        f"{args.out}")
    return 0


def _metrics_line(m: dict, t_end: float, wall_time: float) -> str:
    """The metrics ``polyctl simulate`` prints: the RMS error over the run, then over the window
    from ``t_after_start`` on when the run has one (else what the window would need)."""
    text = f"RMS error {100 * m['rms_err_all_rel']:.2f}% of the reference amplitude over the run"
    after, start = m["rms_err_after_rel"], m["t_after_start"]
    if math.isfinite(after):
        text += f", {100 * after:.2f}% from {start:g} s"
    elif math.isfinite(start):
        text += (f" (no error after the change: its window starts at {start:g} s, 5 s after the "
                 f"last change, and the run ends at {t_end:g} s; use --t-end > {start:g})")
    return text + f"; max |V| {m['max_abs_V']:.3f} V; {wall_time:.2f} s"


def _check_t_end(args, parser) -> None:
    """``--t-end`` against the sample time: a whole number of samples, at least 10."""
    dt = Scenario.__dataclass_fields__["dt"].default
    n = args.t_end / dt
    if n < 10 - 1e-9:
        parser.error(f"argument --t-end: {args.t_end:g} s is shorter than 10 samples of "
                     f"{1e3 * dt:g} ms; give at least --t-end {10 * dt:g}")
    if abs(n - round(n)) > 1e-9 * max(1.0, n):
        parser.error(f"argument --t-end: {args.t_end:g} s is not a whole number of {1e3 * dt:g} ms "
                     f"samples ({n:.4g} samples); e.g. --t-end {round(n) * dt:g}")


def _scenario(args, parser):
    """The Scenario of ``polyctl simulate``'s arguments (parser errors for bad combinations)."""

    p = _scaled_params(args, parser)
    _check_t_end(args, parser)
    changes = [] if args.nominal else (args.change or [(10.0, {"D": 0.8})])
    for t, _ in changes:
        if t >= args.t_end and not args.change:
            parser.error(f"argument --t-end: {args.t_end:g} s ends before the default change of the "
                         f"plant, D=0.8@10 (at 10 s); give --t-end > 10, --nominal, or a --change "
                         f"within the run")
        if t >= args.t_end:
            parser.error(f"argument --change: a change at {t:g} s is not within --t-end "
                         f"{args.t_end:g} s")
    try:
        settings = STRSettings.default(p, v_limit=args.v_limit)
        schedule = Steps(p, changes) if changes else None
        return Scenario(params=p, t_end=args.t_end, schedule=schedule, noise_std=args.noise,
                        seed=args.seed, settings=settings, name="cli"), changes
    except (TypeError, ValueError) as exc:
        parser.error(f"arguments --t-end/--change/--scale/--noise/--v-limit: {exc}")


def _simulate(args, parser) -> int:

    say = _Say(args.quiet)
    engine = engines.get_engine(args.engine)
    try:
        engine.check_controller(args.controller)
    except ValueError as exc:
        parser.error(f"argument --controller: {exc} on engine {args.engine!r}")
    sc, changes = _scenario(args, parser)
    what = ("; ".join(", ".join(f"{k} x {v:g}" for k, v in f.items()) + f" from {t:g} s"
                      for t, f in changes) or "no change")
    say(f"simulating {args.controller} on {args.engine}, {args.t_end:g} s, {what} -> {args.out}")
    _use_agg()
    os.makedirs(args.out, exist_ok=True)
    options = {}
    bar = _samples_progress("simulate", args.quiet) if "progress" in engine.option_names else None
    if bar is not None:
        options["progress"] = bar
    with _elapsed("simulate", args.quiet or bar is not None):
        res = simulate(sc, args.controller, engine=args.engine, **options)
    m = res.metrics
    say(_metrics_line(m, sc.t_end, res.wall_time))
    _save(controllers_plot([res]), os.path.join(args.out, "simulation.png"), args.dpi)
    labels = list(res.output_labels)
    np.savetxt(os.path.join(args.out, "timeseries.csv"),
               np.column_stack([res.time] + [res.outputs[k] for k in labels]), delimiter=",", fmt="%.10g",
               header=",".join(["time"] + labels), comments="")
    _write_json(os.path.join(args.out, "simulation.json"), {
        "controller": args.controller, "engine": args.engine,
        "scenario": {"params": sc.params.as_dict(), "scale": _merged(args.scale),
                     "t_end": sc.t_end, "dt": sc.dt,
                     "changes": [{"t": t, "factors": f} for t, f in changes],
                     "noise_std": sc.noise_std, "seed": sc.seed, "v_limit": args.v_limit},
        "metrics": m, "wall_time_s": res.wall_time})
    say(f"wrote simulation.png, simulation.json, timeseries.csv to {args.out}")
    return 0


#: Accepted column names of ``polyctl identify``'s CSV, by role.
COLUMNS = {"time": ("time", "t"), "V": ("v", "voltage"), "y": ("y", "displacement"),
           "current": ("current", "i")}


def _csv_rows(path: str, parser):
    """``(rows, line numbers, lower-case header)`` of a CSV without its ``#`` comment lines; a
    parser error for a file that cannot be read or has no data rows."""
    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        parser.error(f"argument DATA: cannot read {path!r}: {exc.strerror}")
    lines = [k + 1 for k, r in enumerate(rows) if r and not r[0].lstrip().startswith("#")]
    rows = [rows[k - 1] for k in lines]
    if len(rows) < 2:
        parser.error(f"argument DATA: {path!r} needs a header line and data rows")
    head = [h.strip().lower() for h in rows[0]]
    return rows, lines, head


def _csv_columns(path: str, parser, rows, lines, cols: dict) -> dict:
    """``{role: column}`` of the numbers in the columns ``cols`` (``{role: index}``) of the data
    rows; a parser error naming the line and the column for anything not a finite number."""
    names = {role: rows[0][i].strip() for role, i in cols.items()}
    data = np.empty((len(rows) - 1, len(cols)))
    for k, (line, r) in enumerate(zip(lines[1:], rows[1:])):
        for j, (role, i) in enumerate(cols.items()):
            cell = r[i].strip() if i < len(r) else None
            try:
                data[k, j] = float(cell)
            except (TypeError, ValueError):
                got = "nothing" if cell is None else repr(cell)
                parser.error(f"argument DATA: {path!r} line {line}: column {names[role]!r} is "
                             f"{got}, not a number")
            if not math.isfinite(data[k, j]):
                parser.error(f"argument DATA: {path!r} line {line}: column {names[role]!r} is "
                             f"{cell!r}, not a finite number")
    return {role: data[:, k] for k, role in enumerate(cols)}


def _read_measurements(path: str, parser) -> dict:
    rows, lines, head = _csv_rows(path, parser)
    cols = {}
    for role, names in COLUMNS.items():
        idx = [head.index(n) for n in names if n in head]
        if idx:
            cols[role] = idx[0]
        elif role != "current":
            parser.error(f"argument DATA: {path!r} has no column {role!r} (header {rows[0]}); "
                         f"expected columns time, V, y and optionally current")
    return _csv_columns(path, parser, rows, lines, cols)


#: The library's words in the messages of :func:`polyctl.identify.fit_step_response` and what
#: ``polyctl identify`` offers for them (its options; the starting point is Table 1).
_CLI_WORDS = (
    (", or add admittance data (fit_frequency_response(admittance=...))", " (leave it out of --fit)"),
    ("pass singular='fix'", "pass --singular fix"),
    ("with ``singular=\"raise\"``", "with --singular raise"),
    ("Pass check_units=False", "Pass --no-unit-check"),
    ("(leave it out of `fit`)", "(leave it out of --fit)"),
    ("fit=(", "--fit ("),
    ("the response of `initial`", "the response of the Table 1 actuator"),
    ("different from `initial`", "different from Table 1"),
    ("`initial`", "its Table 1 value"),
)


def cli_words(text: str) -> str:
    """A message of the identification functions in the words of ``polyctl identify``: each
    remedy it suggests names an option of the command line, not a Python argument.

    Parameters
    ----------
    text : str
        A message of :func:`polyctl.identify.fit_step_response` (an error or a summary).

    Returns
    -------
    str

    Examples
    --------
    >>> cli_words("Hold one of them at `initial` (leave it out of `fit`). Or pass singular='fix'.")
    'Hold one of them at its Table 1 value (leave it out of --fit). Or pass --singular fix.'
    """
    for library, cli in _CLI_WORDS:
        text = text.replace(library, cli)
    return text


def _identify(args, parser) -> int:

    say = _Say(args.quiet)
    data = _read_measurements(args.data, parser)
    fields = tuple(args.fit or ("D", "C", "Cm"))
    say(f"identifying {', '.join(fields)} from {len(data['time'])} samples of {args.data} -> "
        f"{args.out}")
    initial = ActuatorParams.paper()
    extra = {}
    if "current" in data:
        extra = {"current": "read and checked; not fitted (the time-domain fit uses y)"}
        say("the current column is read and checked; the time-domain fit uses the displacement y")
    weights = None if args.sigma is None else 1.0 / args.sigma
    _use_agg()
    os.makedirs(args.out, exist_ok=True)
    try:
        with _elapsed("fit", args.quiet):
            fit = fit_step_response(data["time"], data["V"], data["y"], initial=initial, fit=fields,
                                    weights=weights, absolute_sigma=args.sigma is not None,
                                    singular=args.singular, check_units=not args.no_unit_check)
    except (TypeError, ValueError) as exc:
        parser.error(f"arguments DATA/--fit: {cli_words(str(exc))}")
    say(cli_words(fit.summary()))
    _save(fit.plot(), os.path.join(args.out, "fit.png"), args.dpi)
    _write_json(os.path.join(args.out, "fit.json"), {
        "data": os.path.abspath(args.data), "samples": len(data["time"]), "free": list(fit.free),
        "params": fit.params.as_dict(), "initial": fit.initial.as_dict(),
        "stderr": fit.stderr, "rel_stderr": fit.rel_stderr, **extra,
        "residual_std": fit.residual_std, "success": fit.success, "problems": list(fit.problems),
        "message": fit.message, "nfev": fit.nfev})
    say(f"wrote fit.json, fit.png to {args.out}")
    return 0


#: Accepted column names of ``polyctl identify-impedance``'s CSV, by role: the frequency [Hz] and
#: either the real and imaginary parts of Z [ohm] or its magnitude [ohm] and phase [deg].
IMPEDANCE_COLUMNS = {"f": ("frequency", "f", "freq", "f_hz"), "re": ("z_re", "zre", "re", "z'"),
                     "im": ("z_im", "zim", "im", "z''"), "mag": ("z_mag", "|z|", "mag", "magnitude"),
                     "phase": ("phase", "phase_deg", "z_phase")}


def _read_impedance(path: str, parser) -> dict:
    """The columns of an impedance CSV by role (``f`` and ``re``/``im`` or ``mag``/``phase``)."""
    rows, lines, head = _csv_rows(path, parser)
    cols = {}
    for role, names in IMPEDANCE_COLUMNS.items():
        idx = [head.index(n) for n in names if n in head]
        if idx:
            cols[role] = idx[0]
    complete = "f" in cols and ({"re", "im"} <= set(cols) or {"mag", "phase"} <= set(cols))
    if not complete:
        parser.error(f"argument DATA: {path!r} has not the columns needed (header {rows[0]}); "
                     f"expected frequency [Hz] and either z_re, z_im [ohm] or z_mag [ohm], "
                     f"phase [deg]")
    if {"re", "im"} <= set(cols):
        cols.pop("mag", None), cols.pop("phase", None)
    return _csv_columns(path, parser, rows, lines, cols)


def _identify_impedance(args, parser) -> int:
    say = _Say(args.quiet)
    data = _read_impedance(args.data, parser)
    fields = tuple(args.fit or ("D", "R", "C"))
    say(f"identifying {', '.join(fields)} from {len(data['f'])} frequencies of {args.data} -> "
        f"{args.out}")
    if "re" in data:
        form = {"Z": data["re"] + 1j * data["im"]}
    else:
        form = {"magnitude": data["mag"], "phase_deg": data["phase"]}
    weights = None if args.sigma is None else 1.0 / args.sigma
    _use_agg()
    os.makedirs(args.out, exist_ok=True)
    try:
        with _elapsed("fit", args.quiet):
            fit = fit_impedance(data["f"], **form, initial=ActuatorParams.paper(), fit=fields,
                                weights=weights, absolute_sigma=args.sigma is not None,
                                terminal=args.terminal, singular=args.singular,
                                check_units=not args.no_unit_check)
    except (TypeError, ValueError) as exc:
        parser.error(f"arguments DATA/--fit: {cli_words(str(exc))}")
    say(cli_words(fit.summary()))
    _save(fit.plot(), os.path.join(args.out, "fit.png"), args.dpi)
    _write_json(os.path.join(args.out, "fit.json"), {
        "data": os.path.abspath(args.data), "frequencies": len(data["f"]),
        "free": list(fit.free), "params": fit.params.as_dict(), "initial": fit.initial.as_dict(),
        "stderr": fit.stderr, "rel_stderr": fit.rel_stderr, "residual_std": fit.residual_std,
        "success": fit.success, "problems": [cli_words(t) for t in fit.problems],
        "message": cli_words(fit.message), "nfev": fit.nfev})
    say(f"wrote fit.json, fit.png to {args.out}")
    return 0


def _export_c(args, parser) -> int:
    say = _Say(args.quiet)
    try:
        desc = codegen.load_settings(args.settings)
    except OSError as exc:
        parser.error(f"argument SETTINGS: cannot read {args.settings}: {exc.strerror}")
    except ValueError as exc:
        parser.error(f"argument SETTINGS: {exc}")
    try:
        h, c = codegen.export_c(desc, args.out, name=args.name, precision=args.precision)
    except ValueError as exc:
        parser.error(str(exc))
    say(f"wrote {h.name}, {c.name} to {args.out} ({desc['kind']}, {args.precision} precision, "
        f"dt = {desc['dt']!r} s)")
    say(f"compile: cc -std=c99 -O2 -c {c} -o {c.with_suffix('.o')}")
    return 0


# -- parser -----------------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:

    parser = argparse.ArgumentParser(
        prog="polyctl",
        description="Control design for conjugated-polymer (polypyrrole trilayer) actuators.",
        epilog="Each command writes its figures and numbers into --out. 'polyctl COMMAND -h' "
               "lists a command's options.")
    parser.add_argument("--version", action="version", version=f"polyctl {polyctl.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    def common(p, default_out="out"):
        p.add_argument("--out", default=default_out, help=f"output folder (default: ./{default_out})")
        p.add_argument("--dpi", type=_positive("resolution", "dots per inch"), default=120,
                       help="resolution of the PNG files (default 120)")
        p.add_argument("--quiet", action="store_true", help="print nothing")

    rep = sub.add_parser("reproduce", help="reproduce the paper's figures and metrics")
    rep.add_argument("--out", default="out", help="output folder (default: ./out)")
    rep.add_argument("--t-end", type=_horizon, default=30.0,
                     help="closed-loop horizon [s], > 15 (default 30)")
    rep.add_argument("--engine", choices=["sampled", "interconnect"], default=None,
                     help="simulation engine (default: sampled)")
    rep.add_argument("--quiet", action="store_true", help="print nothing")

    scale_help = ("scale the Table 1 parameters, NAME=FACTOR[,NAME=FACTOR...] with NAME in "
                  f"{', '.join(ActuatorParams.__dataclass_fields__)}; repeatable (e.g. --scale D=0.8)")
    bode = sub.add_parser("bode", help="exact against reduced models: Bode and step figures, "
                                       "error table (CSV, JSON)")
    bode.add_argument("--scale", type=_factors, action="append", metavar="NAME=FACTOR",
                      help=scale_help)
    bode.add_argument("--methods", nargs="+", choices=REDUCTION_METHODS, metavar="METHOD",
                      default=["paper", "dc", "fit"],
                      help=f"second-order reductions drawn beside the series N = 1, 2, 3, of "
                           f"{', '.join(REDUCTION_METHODS)} (default: paper dc fit; the table "
                           f"lists all)")
    bode.add_argument("--t-end", type=_positive("duration", "s"), default=20.0,
                      help="step response horizon [s] (default 20)")
    common(bode)

    sim = sub.add_parser("simulate", help="one closed-loop run: figure, metrics (JSON), time "
                                          "series (CSV)")
    sim.add_argument("--controller", choices=list(loops.CONTROLLERS), default="str",
                     help="controller (default: str)")
    sim.add_argument("--engine", choices=list(engines.ENGINES), default=engines.DEFAULT_ENGINE,
                     help=f"simulation engine (default: {engines.DEFAULT_ENGINE})")
    sim.add_argument("--t-end", type=_positive("duration", "s"), default=30.0,
                     help="horizon [s], a whole number of 10 ms samples (default 30)")
    group = sim.add_mutually_exclusive_group()
    group.add_argument("--change", type=_change, action="append", metavar="NAME=FACTOR@TIME",
                       help="a step change of the plant from a time [s] on, factors of the nominal "
                            "values; repeatable (default: the paper's D=0.8@10)")
    group.add_argument("--nominal", action="store_true", help="no change of the plant")
    sim.add_argument("--scale", type=_factors, action="append", metavar="NAME=FACTOR",
                     help="nominal plant: " + scale_help)
    sim.add_argument("--noise", type=_nonnegative("noise level", "m"), default=0.0,
                     help="standard deviation of the measurement noise on y [m] (default 0)")
    sim.add_argument("--seed", type=int, default=0, help="seed of the noise (default 0)")
    sim.add_argument("--v-limit", type=_positive("voltage limit", "V"), default=None,
                     help="saturation of the applied voltage [V] (default: none)")
    common(sim)

    ide = sub.add_parser("identify", help="fit the physical parameters to measured time data: "
                                          "parameters with standard errors (JSON), figure")
    ide.add_argument("data", metavar="DATA",
                     help="CSV with a header: time [s], V [V] (held from each sample to the "
                          "next), y [m] and optionally current [A] (checked, not fitted)")
    ide.add_argument("--fit", nargs="+", choices=list(ActuatorParams.__dataclass_fields__),
                     metavar="NAME", help="parameters to fit, of D h R delta C Cm (default D C Cm)")
    ide.add_argument("--sigma", type=_positive("noise level", "m"), default=None,
                     help="standard deviation of the noise on y [m]: weights the residuals and "
                          "scales the standard errors by it (default: from the residuals)")
    ide.add_argument("--singular", choices=["raise", "fix"], default="raise",
                     help="when the data cannot determine every parameter of --fit: raise an "
                          "error naming the combination (default), or fix: fit what they determine "
                          "and hold the rest at Table 1")
    ide.add_argument("--no-unit-check", action="store_true",
                     help="skip the checks that refuse data in likely wrong units (y more than "
                          "100x from Table 1's response, e.g. mm instead of m; V above 50 V; t "
                          "in ms)")
    common(ide)

    imp = sub.add_parser("identify-impedance", help="fit the physical parameters to an "
                                                    "impedance spectrum: parameters with "
                                                    "standard errors (JSON), figure")
    imp.add_argument("data", metavar="DATA",
                     help="CSV with a header: frequency [Hz] and either z_re, z_im [ohm] or "
                          "z_mag [ohm], phase [deg] of Z = V/I")
    imp.add_argument("--fit", nargs="+", choices=[k for k in ActuatorParams.__dataclass_fields__
                                                  if k != "Cm"],
                     metavar="NAME", help="parameters to fit, of D h R delta C (default D R C; "
                                          "Cm does not enter the impedance)")
    imp.add_argument("--sigma", type=_positive("noise level", "1"), default=None,
                     help="relative noise of Z (0.01 for 1%%): weights the residuals and scales "
                          "the standard errors by it (default: from the residuals)")
    imp.add_argument("--terminal", action="store_true",
                     help="Z is across the trilayer's two double layers in series (halved)")
    imp.add_argument("--singular", choices=["raise", "fix"], default="raise",
                     help="when the data cannot determine every parameter of --fit: raise an "
                          "error naming the combination (default), or fix: fit what they determine "
                          "and hold the rest at Table 1")
    imp.add_argument("--no-unit-check", action="store_true",
                     help="skip the checks that refuse data in likely wrong units or conventions "
                          "(|Z| more than 100x from Table 1's, kohm; the phase's sign; radians)")
    common(imp)

    exp = sub.add_parser("export-c", help="C99 code (one header, one source) of a digital "
                                          "regulator from its settings (JSON of "
                                          "polyctl.codegen.save_settings)")
    exp.add_argument("settings", metavar="SETTINGS",
                     help="JSON written by polyctl.codegen.save_settings(regulator, path)")
    exp.add_argument("--out", default="out", help="output folder (default: ./out)")
    exp.add_argument("--name", default=None,
                     help="prefix of the C names and the files (default: polyctl_str, or "
                          "polyctl_phys for the physical controller)")
    exp.add_argument("--precision", choices=list(codegen.PRECISIONS), default="double",
                     help="floating-point type of the code (default: double)")
    exp.add_argument("--quiet", action="store_true", help="print nothing")

    par = sub.add_parser("params", help="print Table 1 parameters and derived quantities")
    par.add_argument("--out", default="out", help="output folder (default: ./out)")
    par.add_argument("--quiet", action="store_true", help="print nothing")
    for p in sub.choices.values():
        p.set_defaults(subparser=p)
    return parser


_JOBS = {"reproduce": _reproduce, "params": _params, "bode": _bode, "simulate": _simulate,
         "identify": _identify, "identify-impedance": _identify_impedance, "export-c": _export_c}


def main(argv=None) -> int:
    """Run the ``polyctl`` command line.

    Parameters
    ----------
    argv : list of str, optional
        The arguments after the program name; None reads ``sys.argv[1:]``.

    Returns
    -------
    int
        The exit status: 0 on success.

    Raises
    ------
    SystemExit
        For bad arguments (status 2, the message naming the argument on stderr), ``--help`` and
        ``--version`` (status 0).

    Examples
    --------
    >>> import tempfile
    >>> out = tempfile.mkdtemp()
    >>> status = main(["params", "--out", out])
    param         value  unit     meaning
    D             2e-10  m^2/s    ion diffusion coefficient
    ...
    diffusion poles p0, p1 = 0.5483, 4.935 rad/s
    wrote params.json to ...
    >>> status
    0
    >>> main(["bode", "--scale", "D=0"])
    Traceback (most recent call last):
        ...
    SystemExit: 2
    """
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    return _JOBS[args.command](args, args.subparser)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
