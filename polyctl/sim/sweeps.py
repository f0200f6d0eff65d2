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
``isinstance(r, SweepFailure)`` or :func:`failures`. A scenario the engine refuses before any work
(:meth:`polyctl.sim.engines.Engine.preflight`: a run too large, a plant too fast for the sample
time) is a :class:`SweepFailure` at once and never reaches a worker.

Workers that die. A worker killed while it runs a chunk (SIGKILL, ``os._exit``, a segfault in a
user callable, the out-of-memory killer) costs only the scenarios it held:

- at most as many chunks are in flight as the executor has workers, so a death loses only the
  chunks then running. Each lost chunk is split into single scenarios, the *suspects*, which run
  one at a time with nothing else in flight once the other chunks are done: a death then names its
  scenario exactly. A suspect lost again is retried up to ``retries`` times, then reported as a
  :class:`SweepFailure` naming the cause (``BrokenProcessPool: ...``, ``KilledWorker: ...``,
  ``TimeoutError: ...``); every other scenario runs to the end.
- a :class:`~concurrent.futures.ProcessPoolExecutor` is broken for good when one of its workers
  dies: the sweep goes on on a replacement of the same kind (``max_workers``, ``mp_context``,
  ``initializer``), shuts it down at the end and warns (:class:`BrokenExecutorWarning`) that the
  executor passed in cannot be used again.
- on a dask cluster (``client.get_executor()``) each chunk runs in a child process of its dask
  worker, so a run that kills its process kills that child, never the worker: only the culprit
  is lost (``BrokenProcessPool: the process running it died (exit code -9 (SIGKILL)) ...``), the
  cluster keeps all its workers, and no result is recomputed. A dask worker that dies all the
  same is resubmitted by dask up to ``distributed.scheduler.allowed-failures`` times before the
  sweep sees a ``KilledWorker``; each submission has a unique key, so a retry never meets a
  cached failure.
- ``timeout`` [s] bounds each chunk from its submission (with at most one chunk per worker in
  flight, that is from its start; on dask, from the start of the chunk in the worker's child,
  which is then killed): a chunk over time is treated as lost. A task running in a process pool
  cannot be cancelled, so that pool's workers are terminated and the pool replaced; a thread
  keeps running, unseen. Without ``timeout`` a callable that never returns waits forever: give
  one on clusters.

The machinery is :mod:`polyctl.sim.executor`.

Everything sent to a worker must pickle. The schedules (:mod:`polyctl.sim.schedules`), references
(:mod:`polyctl.sim.references`), parameters and settings of polyctl do; a lambda as a reference does
not (such a scenario comes back as a :class:`SweepFailure` from a process pool, and runs in
process).
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .._validate import check_bool, check_float, check_int, check_sequence
from ..regulator.protocol import controller_label
from . import controllers
from .engines import Engine, get_engine

# the executor machinery, importable from here as before
from .executor import (  # noqa: F401
    _Dispatcher,
    _failure_payload,
    _Flight,
    _replacement_pool,
    _slots,
    _Task,
)
from .results import SimulationResult, build_result, check_and_measure, run_events
from .scenario import Scenario, check_scenario
from .simulation import resolve_engine

if TYPE_CHECKING:
    import pandas

__all__ = ["sweep", "SweepResults", "SweepFailure", "SweepWarning", "BrokenExecutorWarning",
           "failures", "metrics_only", "metrics_frame", "common_modes", "DEFAULT_CHUNK",
           "DEFAULT_RETRIES"]

#: Scenarios per batch (and per executor task) by default.
DEFAULT_CHUNK = 64

#: Times a scenario lost with its worker while running alone is run again by default.
DEFAULT_RETRIES = 1
#: Most retries a sweep accepts: a scenario that kills its worker costs one per retry, so a count
#: like 10**400 would never end; 100 is far beyond any transient fault.
MAX_RETRIES = 100


class SweepWarning(RuntimeWarning):
    """Some runs of a sweep failed; their entries are :class:`SweepFailure` objects.

    Also issued when scenarios that could share a batch run apart (one ``t_end`` and ``dt``,
    different ``n_modes``).

    Examples
    --------
    >>> import warnings
    >>> p = pc.ActuatorParams.paper()
    >>> scs = [pc.Scenario(p, t_end=2.0, n_modes=5), pc.Scenario(p, t_end=2.0, n_modes=8)]
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always", SweepWarning)
    ...     res = pc.sweep(scs, progress=False, backend="numpy")
    >>> [type(w.message).__name__ for w in caught], len(res), res.failures
    (['SweepWarning'], 2, [])
    """


class BrokenExecutorWarning(SweepWarning):
    """The executor passed to :func:`sweep` broke (a worker of a process pool died, or was
    terminated after a timeout): the sweep finished on a replacement, and the executor passed in
    cannot be used again.

    Examples
    --------
    A :class:`SweepWarning`, so one filter covers both; to stop at a broken pool instead:

    >>> import warnings
    >>> issubclass(BrokenExecutorWarning, SweepWarning)
    True
    >>> with warnings.catch_warnings():
    ...     warnings.simplefilter("error", BrokenExecutorWarning)
    ...     try:
    ...         warnings.warn(BrokenExecutorWarning("the executor passed to sweep broke"))
    ...     except BrokenExecutorWarning as exc:
    ...         print(f"stopped: {exc}")
    stopped: the executor passed to sweep broke
    """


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
    name : str
        The scenario's name (empty without one).

    Examples
    --------
    >>> f = SweepFailure(3, "str", pc.Scenario(pc.ActuatorParams.paper(), t_end=2.0, name="x"),
    ...                  "ValueError: bad")
    >>> print(f)
    run 3 (scenario 'x', controller 'str') failed: ValueError: bad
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


def failures(results: list | dict) -> list[SweepFailure]:
    """The :class:`SweepFailure` entries of a :func:`sweep` result.

    Parameters
    ----------
    results : list or dict of lists
        What :func:`sweep` returned.

    Returns
    -------
    list of SweepFailure
        The failed runs, in order.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> scs = [pc.Scenario(p, t_end=2.0, name="a"), pc.Scenario(p.scaled(Cm=0.8), t_end=2.0, name="b")]
    >>> failures(pc.sweep(scs, progress=False, backend="numpy"))
    []
    """
    if isinstance(results, dict):
        return [f for v in results.values() for f in failures(v)]
    return [r for r in results if isinstance(r, SweepFailure)]


def metrics_only(result: SimulationResult) -> dict:
    """A light summary of a :class:`~polyctl.SimulationResult` for ``sweep(keep=...)``.

    No time series, so thousands of runs fit in memory and travel cheaply from workers.

    Parameters
    ----------
    result : SimulationResult
        One run.

    Returns
    -------
    dict
        ``{"name", "controller", "engine", "metrics", "wall_time", "events"}``.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> scs = [pc.Scenario(p, t_end=2.0, name="a"), pc.Scenario(p.scaled(Cm=0.8), t_end=2.0, name="b")]
    >>> res = pc.sweep(scs, keep=metrics_only, progress=False, backend="numpy")
    >>> sorted(res[0])
    ['controller', 'engine', 'events', 'metrics', 'name', 'wall_time']
    """
    return {"name": result.scenario.name, "controller": result.controller,
            "engine": result.engine, "metrics": dict(result.metrics),
            "wall_time": result.wall_time, "events": list(result.events)}


def _run_chunk(indices, scenarios, controller, engine, options, keep, token=None):
    """Run one chunk; returns ``[(index, ("ok", result) | ("error", message, traceback)), ...]``.

    Module level so that executors can pickle it. ``token`` (unused) makes every submission a new
    task for executors that cache results by their arguments (dask's ``pure=True`` keys).
    """
    eng = get_engine(engine)
    controller = controllers.fresh(controller)  # each chunk its own controller object
    label = controller_label(controller)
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
                metrics = check_and_measure(sc, controller, eng.name, data)
                events = data["events"] if "events" in data else run_events(data)
                out.append((i, ("ok", {"name": sc.name, "controller": label,
                                       "engine": eng.name, "wall_time": wall,
                                       "metrics": metrics, "events": list(events)})))
                continue
            res = build_result(sc, controller, eng.name, data, wall)
            out.append((i, ("ok", keep(res) if keep else res)))
        except Exception as exc:
            out.append((i, _failure_payload(exc)))
    return out


def _chunks(scenarios, chunk_size: int, eng, skip=()):
    """``[(indices, scenarios), ...]``: compatible groups in first-seen order, each split evenly;
    the indices in ``skip`` are left out."""
    groups = {}
    for i, sc in enumerate(scenarios):
        if i in skip:
            continue
        groups.setdefault(eng.batch_key(sc) if eng.batched else ("one",), []).append(i)
    by_grid = {}
    for key in groups if eng.batched else ():  # (t_end, dt, n_modes, ...)
        by_grid.setdefault(key[:2], []).append(key[2])
    # (a plant of its own, mechanics, a sensor or a delay set the batch's size too: no warning)
    split = {k: sorted(set(m for m in v if isinstance(m, int))) for k, v in by_grid.items()}
    split = {k: v for k, v in split.items() if len(v) > 1}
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


def common_modes(scenarios: Sequence[Scenario]) -> list[Scenario]:
    """``scenarios`` with one plant mode count for those that leave ``n_modes`` to the default.

    The default is the fewest modes within 1% of the exact model, which depends on the
    parameters, so scenarios with different parameters would otherwise need one batch each. They
    get the largest of their defaults (each plant is then at least as accurate as alone).

    Parameters
    ----------
    scenarios : sequence of Scenario
        The scenarios.

    Returns
    -------
    list of Scenario
        The scenarios, those with a different default mode count replaced.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> scs = [pc.Scenario(p, t_end=2.0, name="a"), pc.Scenario(p.scaled(Cm=0.8), t_end=2.0, name="b")]
    >>> [sc.plant_modes for sc in common_modes(scs)]
    [11, 11]
    """
    free = [i for i, sc in enumerate(scenarios) if sc.n_modes is None and sc.plant is None]
    if len(free) < 2:
        return list(scenarios)
    n = max(scenarios[i].plant_modes for i in free)
    out = list(scenarios)
    for i in free:
        if scenarios[i].plant_modes != n:
            out[i] = scenarios[i].replace(n_modes=n)
    return out


class SweepResults(list):
    """The list :func:`sweep` returns: one entry per scenario, in input order.

    Each entry is a result, what ``keep`` made of it, or a :class:`SweepFailure`.

    Attributes
    ----------
    failures : list of SweepFailure
        The failed runs.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> scs = [pc.Scenario(p, t_end=2.0, name="a"), pc.Scenario(p.scaled(Cm=0.8), t_end=2.0, name="b")]
    >>> res = pc.sweep(scs, progress=False, backend="numpy")
    >>> len(res), res.failures
    (2, [])
    """

    @property
    def failures(self) -> list[SweepFailure]:
        return failures(self)

    def to_pandas(self) -> pandas.DataFrame:
        """The metrics of every run as a :class:`pandas.DataFrame`, one row per scenario.

        Works on full results and on :func:`metrics_only` entries. pandas is optional.

        Returns
        -------
        pandas.DataFrame
            Columns ``index``, ``name``, ``controller``, ``engine``, ``wall_time`` [s], ``error`` (the
            failure's message, empty for a run that worked) and one column per metric.

        Raises
        ------
        ImportError
            Without pandas, saying how to install it.
        TypeError
            For an entry without metrics.

        Examples
        --------
        >>> p = pc.ActuatorParams.paper()
        >>> scs = [pc.Scenario(p, t_end=2.0, name="a"), pc.Scenario(p.scaled(Cm=0.8), t_end=2.0, name="b")]
        >>> df = pc.sweep(scs, progress=False, backend="numpy").to_pandas()
        >>> list(df["name"])
        ['a', 'b']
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


def metrics_frame(results: SweepResults | dict) -> pandas.DataFrame:
    """The metrics of a :func:`sweep` result as one :class:`pandas.DataFrame`.

    Parameters
    ----------
    results : SweepResults or dict of SweepResults
        A list, or a dict of lists by controller.

    Returns
    -------
    pandas.DataFrame
        One row per run (columns as :meth:`SweepResults.to_pandas`).

    Raises
    ------
    ImportError
        Without pandas.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> scs = [pc.Scenario(p, t_end=2.0, name="a"), pc.Scenario(p.scaled(Cm=0.8), t_end=2.0, name="b")]
    >>> res = pc.sweep(scs, controller=["str", "fixed"], progress=False, backend="numpy")
    >>> metrics_frame(res).shape[0]
    4
    """
    if isinstance(results, dict):
        import pandas

        return pandas.concat([SweepResults(v).to_pandas() for v in results.values()],
                             ignore_index=True)
    return SweepResults(results).to_pandas()


def sweep(scenarios: Sequence[Scenario], controller: str | Sequence[str] = "str",
          executor: cf.Executor | None = None, progress: bool = True, *,
          engine: str | Engine | None = None, chunk_size: int = DEFAULT_CHUNK,
          keep: Callable[[SimulationResult], object] | None = None, timeout: float | None = None,
          retries: int = DEFAULT_RETRIES, **engine_options) -> SweepResults | dict[str, SweepResults]:
    """Run many scenarios in closed loop.

    Parameters
    ----------
    scenarios : sequence of Scenario
    controller : str or sequence of str
        ``"str"``, ``"fixed"``, ``"oracle"`` (:data:`polyctl.sim.loops.CONTROLLERS`), or several.
    executor : concurrent.futures.Executor, optional
        None runs in the calling process. Otherwise each chunk is one ``executor.submit`` task:
        a ``ProcessPoolExecutor``, a dask ``Client(...).get_executor()``, ... A worker that dies
        costs only the scenarios it held (module docstring); a broken ``ProcessPoolExecutor`` is
        replaced for the rest of the sweep.
    progress : bool
        Show a progress bar over the runs (``tqdm.auto``: a widget in Jupyter, text elsewhere;
        updated per chunk).
    engine : {None, "sampled", "interconnect", "digital"} or Engine
        See :mod:`polyctl.sim.engines`. A batched engine (``"sampled"``) runs each chunk as one
        batch; the others one scenario at a time.
    chunk_size : int
        Most scenarios per batch and per task. Each group of compatible scenarios is split into
        equal chunks of at most this size (1 to 10**9).
    keep : callable, optional
        Applied to each result where it is computed (in the worker); its return value takes the
        result's place, e.g. :func:`metrics_only` to keep memory and transfers small. Must pickle
        to go to an executor (a module-level function).
    timeout : float, optional
        Most seconds [s] a chunk may take on the executor, from its submission; a chunk over time
        is lost (and its scenarios retried alone, as for a dead worker). None: no limit. Ignored
        without an executor.
    retries : int
        Times (>= 0) a scenario lost with its worker while running alone is run again before it
        is reported as a :class:`SweepFailure`, at most :data:`MAX_RETRIES` (100: a larger count
        is a ValueError, since a scenario that kills its worker would be retried without end).
        Ignored without an executor.
    **engine_options
        Passed to the engine and checked by it before any run (unknown names: TypeError).

    Returns
    -------
    SweepResults or dict
        For one controller, a :class:`SweepResults` list with one entry per scenario in input
        order (``.to_pandas()`` gives the metrics as a DataFrame). For a sequence of controllers,
        a dict ``{controller: SweepResults}`` (:func:`metrics_frame` for one DataFrame). If any
        run failed, one :class:`SweepWarning` is issued; if the executor passed in broke, a
        :class:`BrokenExecutorWarning`.

    Notes
    -----
    Scenarios that leave ``n_modes`` to the default get one common mode count (the largest of
    their defaults, :func:`common_modes`), so scenarios with different parameters run as one
    batch; scenarios that still differ in ``t_end``, ``dt`` or ``n_modes`` run as several batches,
    with a :class:`SweepWarning` naming the split. Every scenario is checked by the engine
    (:meth:`~polyctl.sim.engines.Engine.preflight`) before any work; one it refuses comes back
    as a :class:`SweepFailure` without being run.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> scs = [pc.Scenario(p, t_end=2.0, name="a"), pc.Scenario(p.scaled(Cm=0.8), t_end=2.0, name="b")]
    >>> res = sweep(scs, controller="str", progress=False, backend="numpy")
    >>> [r.scenario.name for r in res], res.failures
    (['a', 'b'], [])
    """
    scs = [check_scenario(sc, f"scenarios[{i}]") for i, sc in enumerate(check_sequence(
        scenarios, "scenarios", "a sequence of Scenario", single=()))]
    single = controllers.one_controller(controller)
    given = check_sequence(controller, "controller", "a controller (a name, an object with step, "
                           "or a python-control system) or a sequence of them",
                           controllers.one_controller)
    if not given:
        raise ValueError("controller must name at least one controller")
    if engine is None:
        chosen = {resolve_engine(None, c, scs[0]) if scs else None for c in given}
        if len(chosen) > 1:
            raise ValueError(f"the controllers {[controller_label(c) for c in given]} run on "
                             f"different engines by default ({sorted(map(str, chosen))}); give "
                             f"engine= or sweep them apart")
        engine = chosen.pop()
    eng = get_engine(engine)
    checked = [eng.check_controller(c) for c in given]
    if len(set(map(_key, given))) != len(given):
        raise ValueError(f"controllers must be distinct, got {[controller_label(c) for c in given]}")
    ctrls = checked
    chunk_size = check_int(chunk_size, "chunk_size", 1, 10**9)
    if keep is not None and not callable(keep):
        raise TypeError(f"keep must be callable or None, got {type(keep).__name__}")
    if "progress" in engine_options:
        raise TypeError("progress is sweep's own argument (a bool), not an engine option here")
    options = eng.check_options(engine_options)
    if executor is not None and not isinstance(executor, cf.Executor):
        raise TypeError(f"executor must be a concurrent.futures.Executor, got "
                        f"{type(executor).__name__}")
    progress = check_bool(progress, "progress")
    if timeout is not None:
        timeout = check_float(timeout, "timeout", "s", positive=True)
    # at most MAX_RETRIES: each retry of a scenario that kills its worker costs a worker
    retries = check_int(retries, "retries", 0, MAX_RETRIES)

    runs = common_modes(scs) if eng.batched else scs
    # no work started that cannot finish
    refused = {i: _failure_payload(exc) for i, exc in eng.preflight_all(runs, options).items()}
    chunks = _chunks(runs, chunk_size, eng, skip=refused) if runs else []
    tasks = [(c, idx, part) for c in ctrls for idx, part in chunks]
    results = {c: SweepResults([None] * len(scs)) for c in ctrls}
    bar = None
    if progress and scs:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(scs) * len(ctrls), desc="sweep", unit="run")

    def store(c, payload):
        for i, entry in payload:
            if entry[0] == "ok":
                results[c][i] = entry[1]
            else:
                results[c][i] = SweepFailure(index=i, controller=c, scenario=scs[i],
                                             error=entry[1], traceback=entry[2])
        if bar is not None:
            bar.update(len(payload))

    try:
        for c in ctrls:
            if refused:
                store(c, list(refused.items()))
        if executor is None:
            for c, idx, part in tasks:
                store(c, _run_chunk(idx, part, c, eng.name, options, keep))
        else:
            dispatcher = _Dispatcher(executor, _run_chunk, (eng.name, options, keep), timeout,
                                     retries, store)
            dispatcher.run(tasks)
            if dispatcher.broke:
                warnings.warn(BrokenExecutorWarning(
                    f"the executor passed to sweep broke ({dispatcher.broke}): the sweep finished "
                    f"on {len(dispatcher.replacements)} replacement(s) of the same kind, now shut "
                    f"down; the executor passed in cannot be used again: create a new one"),
                    stacklevel=2)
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
    if single:
        return results[ctrls[0]]
    return {g: results[c] for g, c in zip(given, ctrls)}


def _key(controller):
    """A controller's identity for the distinctness check: a name, or the object."""
    return controller if isinstance(controller, str) else id(controller)
