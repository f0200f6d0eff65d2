"""Many closed-loop runs: in process and batched, or spread over any ``concurrent.futures.Executor``.

:func:`sweep` groups the scenarios that can share one batch of the sampled engine (same ``t_end``,
``dt`` and number of plant modes, :meth:`polyctl.sim.engines.Engine.batch_key`), cuts each group
into chunks and runs every chunk through the engine, either in the calling process or as one task
of an executor (a :class:`concurrent.futures.ProcessPoolExecutor`, or
``distributed.Client(...).get_executor()`` for a dask cluster: ``pip install polyctl[dask]``).

Failures. A run that raises (a reference or schedule that fails part-way, a diverging loop whose
signals become non-finite, a scenario that cannot be sent to a worker) does not stop the others:
its entry in the returned list is a :class:`SweepFailure` saying which run (index, scenario name,
controller) and why, and one :class:`SweepWarning` summarises all failures. A chunk that fails as a
whole is re-run one scenario at a time, so only the failing scenarios are lost. Check with
``isinstance(r, SweepFailure)`` or :func:`failures`.

Everything sent to a worker must pickle. The schedules (:mod:`polyctl.sim.schedules`), references
(:mod:`polyctl.sim.references`), parameters and settings of polyctl do; a lambda as a reference does
not (such a scenario comes back as a :class:`SweepFailure` from a process pool, and runs in
process).
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import time
import traceback
import warnings
from dataclasses import dataclass

import numpy as np

from .._validate import check_int
from .engines import get_engine
from .results import build_result, check_and_measure
from .scenario import check_scenario

__all__ = ["sweep", "SweepResults", "SweepFailure", "SweepWarning", "failures", "metrics_only",
           "metrics_frame", "common_modes", "DEFAULT_CHUNK"]

#: Scenarios per batch (and per executor task) by default.
DEFAULT_CHUNK = 64



class SweepWarning(RuntimeWarning):
    """Some runs of a sweep failed; their entries are :class:`SweepFailure` objects."""


@dataclass
class SweepFailure:
    """A run of :func:`sweep` that raised instead of returning a result.

    Attributes
    ----------
    index : int
        Position of the scenario in the input.
    controller : str
    scenario : Scenario
    error : str
        ``"ExceptionType: message"``.
    traceback : str
        The formatted traceback, from the worker where the run failed.
    """

    index: int
    controller: str
    scenario: object
    error: str
    traceback: str = ""

    @property
    def name(self) -> str:
        return getattr(self.scenario, "name", "") or ""

    def __str__(self) -> str:
        return (f"run {self.index} (scenario {self.name!r}, controller {self.controller!r}) "
                f"failed: {self.error}")


def failures(results) -> list[SweepFailure]:
    """The :class:`SweepFailure` entries of a :func:`sweep` result (a list, or a dict of lists)."""
    if isinstance(results, dict):
        return [f for v in results.values() for f in failures(v)]
    return [r for r in results if isinstance(r, SweepFailure)]


def metrics_only(result) -> dict:
    """A light summary of a :class:`~polyctl.metrics.SimulationResult` for ``sweep(keep=...)``.

    ``{"name", "controller", "metrics", "wall_time"}``: no time series, so thousands of runs fit in
    memory and travel cheaply from workers.
    """
    return {"name": result.scenario.name, "controller": result.controller,
            "engine": result.engine, "metrics": dict(result.metrics),
            "wall_time": result.wall_time}


def _failure_payload(exc: BaseException) -> tuple:
    return ("error", f"{type(exc).__name__}: {exc}",
            "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)))


def _run_chunk(indices, scenarios, controller, engine, options, keep):
    """Run one chunk; returns ``[(index, ("ok", result) | ("error", message, traceback)), ...]``.

    Module level so that executors can pickle it.
    """
    eng = get_engine(engine)
    out = []
    if not eng.batched:
        for i, sc in zip(indices, scenarios):
            try:
                t0 = time.perf_counter()
                data = eng.run([sc], controller, options)[0]
                res = build_result(sc, controller, eng.name, data, time.perf_counter() - t0)
                out.append((i, ("ok", keep(res) if keep else res)))
            except Exception as exc:
                out.append((i, _failure_payload(exc)))
        return out
    t0 = time.perf_counter()
    try:
        # a diverging run turns non-finite in its own row of the batch; build_result reports it
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            datas = eng.run(scenarios, controller, options)
    except Exception as exc:
        if len(scenarios) == 1:
            return [(indices[0], _failure_payload(exc))]
        # isolate the failing scenario(s): one at a time
        for i, sc in zip(indices, scenarios):
            out.extend(_run_chunk([i], [sc], controller, engine, options, keep))
        return out
    wall = (time.perf_counter() - t0) / len(scenarios)  # each run's share of the batch
    for i, sc, data in zip(indices, scenarios, datas):
        try:
            if keep is metrics_only:  # the same summary without building the time series object
                out.append((i, ("ok", {"name": sc.name, "controller": controller,
                                       "engine": eng.name, "wall_time": wall,
                                       "metrics": check_and_measure(sc, controller, eng.name,
                                                                    data)})))
                continue
            res = build_result(sc, controller, eng.name, data, wall)
            out.append((i, ("ok", keep(res) if keep else res)))
        except Exception as exc:
            out.append((i, _failure_payload(exc)))
    return out


def _chunks(scenarios, chunk_size: int, eng):
    """``[(indices, scenarios), ...]``: compatible groups in first-seen order, each split evenly."""
    groups = {}
    for i, sc in enumerate(scenarios):
        groups.setdefault(eng.batch_key(sc) if eng.batched else ("one",), []).append(i)
    by_grid = {}
    for key in groups if eng.batched else ():  # (t_end, dt, n_modes, ...)
        by_grid.setdefault(key[:2], []).append(key[2])
    split = {k: v for k, v in by_grid.items() if len(v) > 1}
    if split:
        warnings.warn(SweepWarning(
            f"scenarios with one t_end and dt but different n_modes run as separate batches of "
            f"the {eng.name!r} engine: (t_end, dt) -> n_modes {split}; give them one n_modes (or "
            f"leave it None) to run as one batch"), stacklevel=3)
    out = []
    for idx in groups.values():
        n_chunks = math.ceil(len(idx) / chunk_size)
        for part in np.array_split(np.array(idx), n_chunks):
            part = [int(i) for i in part]
            out.append((part, [scenarios[i] for i in part]))
    return out


def common_modes(scenarios) -> list:
    """``scenarios`` with one plant mode count for those that leave ``n_modes`` to the default.

    The default is the fewest modes within 1% of the exact model, which depends on the
    parameters, so scenarios with different parameters would otherwise need one batch each. They
    get the largest of their defaults (each plant is then at least as accurate as alone).
    """
    free = [i for i, sc in enumerate(scenarios) if sc.n_modes is None]
    if len(free) < 2:
        return list(scenarios)
    n = max(scenarios[i].plant_modes for i in free)
    out = list(scenarios)
    for i in free:
        if scenarios[i].plant_modes != n:
            out[i] = scenarios[i].replace(n_modes=n)
    return out


class SweepResults(list):
    """The list :func:`sweep` returns: one entry per scenario, in input order (a result, what
    ``keep`` made of it, or a :class:`SweepFailure`)."""

    @property
    def failures(self) -> list[SweepFailure]:
        return failures(self)

    def to_pandas(self):
        """The metrics of every run as a :class:`pandas.DataFrame`, one row per scenario.

        Columns: ``index``, ``name``, ``controller``, ``engine``, ``wall_time`` [s], ``error`` (the
        failure's message, empty for a run that worked) and one column per metric. Works on full
        results and on :func:`metrics_only` entries. pandas is optional (ImportError saying so).
        """
        try:
            import pandas
        except ImportError as exc:
            raise ImportError("SweepResults.to_pandas() needs pandas: pip install pandas "
                              "(or polyctl[pandas])") from exc
        rows = []
        for i, r in enumerate(self):
            if isinstance(r, SweepFailure):
                rows.append({"index": i, "name": r.name, "controller": r.controller,
                             "engine": "", "wall_time": float("nan"), "error": r.error})
            elif isinstance(r, dict) and "metrics" in r:
                rows.append({"index": i, "name": r.get("name", ""),
                             "controller": r.get("controller", ""), "engine": r.get("engine", ""),
                             "wall_time": r.get("wall_time", float("nan")), "error": "",
                             **r["metrics"]})
            elif hasattr(r, "metrics"):
                rows.append({"index": i, "name": getattr(r.scenario, "name", ""),
                             "controller": r.controller, "engine": r.engine,
                             "wall_time": r.wall_time, "error": "", **r.metrics})
            else:
                raise TypeError(f"entry {i} has no metrics ({type(r).__name__}); to_pandas needs "
                                f"results or metrics_only entries")
        return pandas.DataFrame(rows)


def metrics_frame(results):
    """The metrics of a :func:`sweep` result (a list, or a dict of lists by controller) as one
    :class:`pandas.DataFrame`."""
    if isinstance(results, dict):
        import pandas

        return pandas.concat([SweepResults(v).to_pandas() for v in results.values()],
                             ignore_index=True)
    return SweepResults(results).to_pandas()


def sweep(scenarios, controller="str", executor=None, progress=True, *, engine=None,
          chunk_size: int = DEFAULT_CHUNK, keep=None, **engine_options):
    """Run many scenarios in closed loop.

    Parameters
    ----------
    scenarios : sequence of Scenario
    controller : str or sequence of str
        ``"str"``, ``"fixed"``, ``"oracle"`` (:data:`polyctl.sim.loops.CONTROLLERS`), or several.
    executor : concurrent.futures.Executor, optional
        None runs in the calling process. Otherwise each chunk is one ``executor.submit`` task:
        a ``ProcessPoolExecutor``, a dask ``Client(...).get_executor()``, ...
    progress : bool
        Show a progress bar over the runs (``tqdm.auto``: a widget in Jupyter, text elsewhere;
        updated per chunk).
    engine : {None, "sampled", "interconnect", "digital"} or Engine
        See :mod:`polyctl.sim.engines`. A batched engine (``"sampled"``) runs each chunk as one
        batch; the others one scenario at a time.
    chunk_size : int
        Most scenarios per batch and per task. Each group of compatible scenarios is split into
        equal chunks of at most this size.
    keep : callable, optional
        Applied to each result where it is computed (in the worker); its return value takes the
        result's place, e.g. :func:`metrics_only` to keep memory and transfers small. Must pickle
        to go to an executor (a module-level function).
    **engine_options
        Passed to the engine and checked by it before any run (unknown names: TypeError).

    Returns
    -------
    SweepResults or dict
        For one controller, a :class:`SweepResults` list with one entry per scenario in input
        order (``.to_pandas()`` gives the metrics as a DataFrame). For a sequence of controllers,
        a dict ``{controller: SweepResults}`` (:func:`metrics_frame` for one DataFrame). If any
        run failed, one :class:`SweepWarning` is issued.

    Notes
    -----
    Scenarios that leave ``n_modes`` to the default get one common mode count (the largest of
    their defaults, :func:`common_modes`), so scenarios with different parameters run as one
    batch; scenarios that still differ in ``t_end``, ``dt`` or ``n_modes`` run as several batches,
    with a :class:`SweepWarning` naming the split.
    """
    scs = [check_scenario(sc, f"scenarios[{i}]") for i, sc in enumerate(scenarios)]
    eng = get_engine(engine)
    single = isinstance(controller, str)
    ctrls = [controller] if single else list(controller)
    if not ctrls:
        raise ValueError("controller must name at least one controller")
    for c in ctrls:
        eng.check_controller(c)
    if len(set(ctrls)) != len(ctrls):
        raise ValueError(f"controllers must be distinct, got {ctrls}")
    chunk_size = check_int(chunk_size, "chunk_size", 1)
    if keep is not None and not callable(keep):
        raise TypeError(f"keep must be callable or None, got {type(keep).__name__}")
    if "progress" in engine_options:
        raise TypeError("progress is sweep's own argument (a bool), not an engine option here")
    options = eng.check_options(engine_options)
    if executor is not None and not isinstance(executor, cf.Executor):
        raise TypeError(f"executor must be a concurrent.futures.Executor, got "
                        f"{type(executor).__name__}")
    if not isinstance(progress, (bool, np.bool_)):
        raise TypeError(f"progress must be a bool, got {type(progress).__name__} {progress!r}")

    runs = common_modes(scs) if eng.batched else scs
    chunks = _chunks(runs, chunk_size, eng) if runs else []
    tasks = [(c, idx, part) for c in ctrls for idx, part in chunks]
    results = {c: SweepResults([None] * len(scs)) for c in ctrls}
    bar = None
    if progress and scs:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(scs) * len(ctrls), desc="sweep", unit="run")

    def store(c, idx, part, payload):
        for i, entry in payload:
            if entry[0] == "ok":
                results[c][i] = entry[1]
            else:
                results[c][i] = SweepFailure(index=i, controller=c, scenario=scs[i],
                                             error=entry[1], traceback=entry[2])
        if bar is not None:
            bar.update(len(part))

    try:
        if executor is None:
            for c, idx, part in tasks:
                store(c, idx, part, _run_chunk(idx, part, c, eng.name, options, keep))
        else:
            pending = {}

            def submit(task):
                c, idx, part = task
                try:
                    fut = executor.submit(_run_chunk, idx, part, c, eng.name, options, keep)
                except Exception as exc:  # e.g. the executor is shut down or broken
                    lost(task, exc)
                else:
                    pending[fut] = task

            def lost(task, exc):
                # the task as a whole failed (a scenario that does not pickle, a lost worker):
                # retry its scenarios one by one, so that only the failing ones are lost
                c, idx, part = task
                if len(idx) > 1:
                    for i, sc in zip(idx, part):
                        submit((c, [i], [sc]))
                else:
                    store(c, idx, part, [(idx[0], _failure_payload(exc))])

            for task in tasks:
                submit(task)
            while pending:
                done, _ = cf.wait(list(pending), return_when=cf.FIRST_COMPLETED)
                for fut in done:
                    task = pending.pop(fut)
                    try:
                        payload = fut.result()
                    except Exception as exc:
                        lost(task, exc)
                    else:
                        store(*task, payload)
    finally:
        if bar is not None:
            bar.close()

    failed = failures(results)
    if failed:
        failed.sort(key=lambda f: (f.index, f.controller))
        n_runs = len(scs) * len(ctrls)
        first = failed[0]
        warnings.warn(SweepWarning(f"{len(failed)} of {n_runs} runs failed; their entries are "
                                   f"SweepFailure objects. First: {first}"), stacklevel=2)
    return results[ctrls[0]] if single else results
