"""Many closed-loop runs: in process and batched, or spread over any ``concurrent.futures.Executor``.

:func:`sweep` groups the scenarios that can share one batch of the sampled engine (same ``t_end``,
``dt`` and number of plant modes, :func:`polyctl.engine.batch_key`), cuts each group into chunks
and runs every chunk with :func:`polyctl.engine.simulate_batch`, either in the calling process or as
one task of an executor (a :class:`concurrent.futures.ProcessPoolExecutor`, or
``distributed.Client(...).get_executor()`` for a dask cluster: ``pip install polyctl[dask]``).

Failures. A run that raises (a reference or schedule that fails part-way, a diverging loop whose
signals become non-finite, a scenario that cannot be sent to a worker) does not stop the others:
its entry in the returned list is a :class:`SweepFailure` saying which run (index, scenario name,
controller) and why, and one :class:`SweepWarning` summarises all failures. A chunk that fails as a
whole is re-run one scenario at a time, so only the failing scenarios are lost. Check with
``isinstance(r, SweepFailure)`` or :func:`failures`.

Everything sent to a worker must pickle. The schedules (:mod:`polyctl.schedules`), references
(:mod:`polyctl.references`), parameters and settings of polyctl do; a lambda as a reference does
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

from .sampled import batch_key, simulate_batch
from .scenario import Scenario
from .simulation import CONTROLLERS, ENGINES, finish_result, simulate

__all__ = ["sweep", "SweepFailure", "SweepWarning", "failures", "metrics_only", "DEFAULT_CHUNK"]

#: Scenarios per batch (and per executor task) by default.
DEFAULT_CHUNK = 64

#: Options :func:`sweep` passes on to each engine.
_ENGINE_OPTIONS = {"sampled": ("dt", "schedule_dt"), "interconnect": ("rtol", "atol", "method")}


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
            "metrics": dict(result.metrics), "wall_time": result.wall_time}


def _failure_payload(exc: BaseException) -> tuple:
    return ("error", f"{type(exc).__name__}: {exc}",
            "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)))


def _run_chunk(indices, scenarios, controller, engine, options, keep):
    """Run one chunk; returns ``[(index, ("ok", result) | ("error", message, traceback)), ...]``.

    Module level so that executors can pickle it.
    """
    out = []
    if engine == "interconnect":
        for i, sc in zip(indices, scenarios):
            try:
                res = simulate(sc, controller, engine="interconnect", **options)
                out.append((i, ("ok", keep(res) if keep else res)))
            except Exception as exc:
                out.append((i, _failure_payload(exc)))
        return out
    t0 = time.perf_counter()
    try:
        # a diverging run turns non-finite in its own row of the batch; finish_result reports it
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            datas = simulate_batch(scenarios, controller, **options)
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
            res = finish_result(sc, controller, "sampled", data, wall)
            out.append((i, ("ok", keep(res) if keep else res)))
        except Exception as exc:
            out.append((i, _failure_payload(exc)))
    return out


def _chunks(scenarios, chunk_size: int):
    """``[(indices, scenarios), ...]``: compatible groups in first-seen order, each split evenly."""
    groups = {}
    for i, sc in enumerate(scenarios):
        groups.setdefault(batch_key(sc), []).append(i)
    out = []
    for idx in groups.values():
        n_chunks = math.ceil(len(idx) / chunk_size)
        for part in np.array_split(np.array(idx), n_chunks):
            part = [int(i) for i in part]
            out.append((part, [scenarios[i] for i in part]))
    return out


def sweep(scenarios, controller="str", executor=None, progress=True, *, engine=None,
          chunk_size: int = DEFAULT_CHUNK, keep=None, **engine_options):
    """Run many scenarios in closed loop.

    Parameters
    ----------
    scenarios : sequence of Scenario
    controller : str or sequence of str
        ``"str"``, ``"fixed"``, ``"oracle"`` (:data:`polyctl.CONTROLLERS`), or several of them.
    executor : concurrent.futures.Executor, optional
        None runs in the calling process. Otherwise each chunk is one ``executor.submit`` task:
        a ``ProcessPoolExecutor``, a dask ``Client(...).get_executor()``, ...
    progress : bool
        Show a tqdm progress bar over the runs (updated per chunk).
    engine : {None, "sampled", "interconnect"}
        None / ``"sampled"`` batches each chunk in :func:`polyctl.engine.simulate_batch`;
        ``"interconnect"`` runs :func:`polyctl.simulate` one scenario at a time (slow; a check).
    chunk_size : int
        Most scenarios per batch and per task. Each group of compatible scenarios is split into
        equal chunks of at most this size.
    keep : callable, optional
        Applied to each :class:`~polyctl.metrics.SimulationResult` where it is computed (in the
        worker); its return value takes the result's place, e.g. :func:`metrics_only` to keep
        memory and transfers small. Must pickle to go to an executor (a module-level function).
    **engine_options
        Passed to the engine: ``dt``, ``schedule_dt`` for the sampled engine
        (:func:`polyctl.engine.simulate_batch`); ``method``, ``rtol``, ``atol`` for the
        interconnect engine. Anything else is a TypeError before any run.

    Returns
    -------
    list or dict
        For one controller, a list with one entry per scenario in input order: a
        :class:`~polyctl.metrics.SimulationResult` (or what ``keep`` made of it), or a
        :class:`SweepFailure` for a run that failed. For a sequence of controllers, a dict
        ``{controller: list}``. If any run failed, one :class:`SweepWarning` is issued.
    """
    scs = list(scenarios)
    for i, sc in enumerate(scs):
        if not isinstance(sc, Scenario):
            raise TypeError(f"scenarios[{i}] must be a polyctl.Scenario, got {type(sc).__name__}")
    single = isinstance(controller, str)
    ctrls = [controller] if single else list(controller)
    if not ctrls:
        raise ValueError("controller must name at least one controller")
    for c in ctrls:
        if not isinstance(c, str) or c not in CONTROLLERS:
            raise ValueError(f"unknown controller {c!r}; valid: {list(CONTROLLERS)}")
    if len(set(ctrls)) != len(ctrls):
        raise ValueError(f"controllers must be distinct, got {ctrls}")
    engine = "sampled" if engine is None else engine
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; valid: {list(ENGINES)} or None")
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    if keep is not None and not callable(keep):
        raise TypeError(f"keep must be callable or None, got {type(keep).__name__}")
    valid = _ENGINE_OPTIONS[engine]
    unknown = sorted(set(engine_options) - set(valid))
    if unknown:
        raise TypeError(f"unknown option(s) {unknown} for engine {engine!r}; valid: {list(valid)}")
    if executor is not None and not isinstance(executor, cf.Executor):
        raise TypeError(f"executor must be a concurrent.futures.Executor, got "
                        f"{type(executor).__name__}")

    chunks = _chunks(scs, chunk_size) if scs else []
    tasks = [(c, idx, part) for c in ctrls for idx, part in chunks]
    results = {c: [None] * len(scs) for c in ctrls}
    bar = None
    if progress and scs:
        from tqdm import tqdm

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
                store(c, idx, part, _run_chunk(idx, part, c, engine, engine_options, keep))
        else:
            pending = {}

            def submit(task):
                c, idx, part = task
                try:
                    fut = executor.submit(_run_chunk, idx, part, c, engine, engine_options, keep)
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
