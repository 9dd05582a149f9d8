"""Run many independent protocol runs, each writing its own run file, through Dask.

A sweep is a list of :class:`Task` (one protocol run, one run file).  :func:`run_sweep`
sends them to

- a :class:`distributed.LocalCluster` with one single-threaded worker *process* per core
  (the default: the numba kernels are serial by design, see ``simcore.config``, and a
  process per run keeps the GIL and numba's caches out of each other's way);
- an existing scheduler, ``scheduler="tcp://host:8786"`` (``Client(address)``), for a
  cluster started elsewhere (``dask scheduler`` / ``dask worker --nthreads 1``);
- or ``scheduler="serial"``: the same tasks one after the other in this process, without
  Dask (tests, debugging, machines without a working ``distributed``).

Reruns are cheap and safe: a task whose run file exists with ``parameters.complete`` True is
*skipped* (only its optional analysis runs again); an incomplete file with a checkpoint is
*resumed* bit for bit (:func:`simcore.protocols.resume`); an incomplete file without one
(killed before its first chunk) or an unreadable file is *restarted* with ``overwrite``.
A task that raises is reported as ``failed`` with its error and does not stop the others.

Each task may carry an ``analyse`` callable (a module-level function, so that it pickles to
a worker) run in the worker on the finished file; its return value (a dict of plain numbers)
comes back in :attr:`TaskResult.analysis`.  The analysis therefore runs in parallel too.
"""
from __future__ import annotations

import dataclasses
import os
import sys
import time
import traceback
from collections.abc import Callable, Sequence

from simcore.integrate import IntegratorSettings
from simcore.system import SystemParams

__all__ = ["Task", "TaskResult", "run_status", "run_task", "run_sweep", "PROTOCOLS"]

#: protocol name -> function name in :mod:`simcore.protocols`
PROTOCOLS = {"steady-shear": "steady_shear", "step-strain": "step_strain", "stress-ramp": "stress_ramp",
             "stress-flow": "stress_flow"}
#: the constant-stress protocols (:mod:`simcore.stress`): settings are ``RampSettings``; an
#: incomplete ramp continues from its last static point, an incomplete flow run restarts
STRESS = ("stress-ramp", "stress-flow")


@dataclasses.dataclass(frozen=True)
class Task:
    """One protocol run.

    Parameters
    ----------
    name : str
        Label for progress lines and tables (unique within a sweep).
    path : str
        Run file to write.
    protocol : {"steady-shear", "step-strain", "stress-ramp", "stress-flow"}
    params : SystemParams
    settings : IntegratorSettings or None
        None: the protocol's default.
    options : tuple of (str, value)
        Keyword arguments of the protocol (``rate``, ``strain`` / ``gamma``, ``t_end``), as
        pairs so that the task stays hashable.
    analyse : callable or None
        ``analyse(path) -> dict``, run in the worker after the run is complete.
    """

    name: str
    path: str
    protocol: str
    params: SystemParams
    settings: IntegratorSettings | None = None
    options: tuple = ()
    analyse: Callable | None = None

    def __post_init__(self):
        if self.protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {tuple(PROTOCOLS)}, got {self.protocol!r}")


@dataclasses.dataclass(frozen=True)
class TaskResult:
    """What happened to one task.

    ``status`` is ``"run"`` (fresh), ``"skipped"`` (complete file found), ``"resumed"``,
    ``"restarted"`` or ``"failed"``; ``wall_s`` is the wall time of the task in its worker
    (protocol plus analysis); ``run_wall_s`` the wall time of the protocol run that wrote the
    file, summed over its resumes (stored in the file as ``parameters/run_wall_s``, so a skipped
    task reports the original run's; NaN for a file written without it); ``error`` the message
    of a failure.
    """

    name: str
    path: str
    status: str
    wall_s: float
    analysis: dict | None = None
    error: str | None = None
    worker: str = ""
    run_wall_s: float = float("nan")


#: what a run file written before an attribute existed did (``rkc`` files without ``local_steps``: one global step)
OLDER_FILES = {"local_steps": False}


def run_status(path, expected: dict | None = None) -> str:
    """State of a run file: ``"missing"``, ``"complete"``, ``"resumable"``, ``"stale"``, ``"broken"`` or
    ``"stopped"``.

    ``"broken"`` covers a file that is not a readable run file and an incomplete file with
    no checkpoint yet; ``"stale"`` a file whose parameters differ from ``expected`` (e.g.
    made with another integrator); all three are restarted by :func:`run_task`.  ``"stopped"``:
    a run that ended at a failed step (its ``stopped`` attribute); with the same settings it would
    fail again, so :func:`run_task` reports it as failed without running it.
    """
    from simcore import runfile

    path = os.fspath(path)
    if not os.path.exists(path):
        return "missing"
    try:
        attrs = runfile.read_parameters(path)
    except (OSError, ValueError, KeyError):
        return "broken"
    if expected is not None and any(str(attrs.get(k, OLDER_FILES.get(k))) != str(v) for k, v in expected.items()):
        return "stale"  # made with other dynamics (another integrator or step, or local steps or not): rerun it
    if bool(attrs.get("complete", False)):
        return "complete"
    if attrs.get("stopped"):
        return "stopped"
    try:
        runfile.read_checkpoint(path)
    except (OSError, ValueError, KeyError):
        return "broken"
    return "resumable"


def run_task(task: Task) -> TaskResult:
    """Run (or skip, resume, restart) one task; never raises for a failing run."""
    from simcore import protocols, runfile

    t_start = t0 = time.perf_counter()
    worker = f"{os.uname().nodename}:{os.getpid()}"
    try:
        state = run_status(task.path, _dynamics(task))
        if state == "complete":
            status, t0 = "skipped", None
        elif state == "stopped":
            why = runfile.read_parameters(task.path)["stopped"]
            raise RuntimeError(f"{task.path} stopped at a failed step, as it would again with these settings "
                               f"({why}); remove it or change the settings")
        elif task.protocol in STRESS:
            _start(task, overwrite=state != "missing", resume=state != "stale")
            status = "run" if state == "missing" else "restarted"
        elif state == "resumable":
            try:
                protocols.resume(task.path)
                status = "resumed"
            except Exception:  # a checkpoint from another code version, say: start afresh
                status = None
            if status is None:
                _start(task, overwrite=True)
                status = "restarted"
        else:
            _start(task, overwrite=state in ("broken", "stale"))
            status = "run" if state == "missing" else "restarted"
        run_wall = _record_run_wall(task.path, t0, added=status == "resumed")
        analysis = task.analyse(task.path) if task.analyse is not None else None
    except Exception as exc:  # reported, not raised: one bad point must not sink a sweep
        tb = traceback.format_exc(limit=4)
        return TaskResult(task.name, task.path, "failed", time.perf_counter() - t_start,
                          error=f"{type(exc).__name__}: {exc}\n{tb}", worker=worker)
    return TaskResult(task.name, task.path, status, time.perf_counter() - t_start, analysis, worker=worker,
                      run_wall_s=run_wall)


def _record_run_wall(path, t0, added: bool) -> float:
    """The protocol's wall time since ``t0`` stored in the run file (added to the stored one after a
    resume); with ``t0`` None (a skipped task) only read.  NaN where the file has none."""
    from simcore import runfile

    stored = float(runfile.read_parameters(path).get("run_wall_s", float("nan")))
    if t0 is None:
        return stored
    wall = time.perf_counter() - t0 + (stored if added and stored == stored else 0.0)
    runfile.annotate(path, {"run_wall_s": wall})
    return wall


def _dynamics(task: Task) -> dict:
    """What a run file must say about its dynamics to count as this task's run."""
    from simcore.integrate import default_settings

    if task.protocol in STRESS:
        from simcore.stress import RampSettings

        rs = task.settings or RampSettings()
        return {"minimiser": rs.method, "ramp_dt": rs.dt, "ramp_ftol": rs.ftol}
    from simcore.settings import ShearDrive, run_attributes

    protocol = "step-strain" if task.protocol == "step-strain" else "steady-shear"
    opts = dict(task.options)
    rate = None if protocol == "step-strain" else opts.get("rate", ShearDrive.rate)
    record = opts.get("record")
    st = task.settings or default_settings(task.params.dim, protocol=protocol, gamma=opts.get("gamma"), rate=rate,
                                           bubbles=task.params.n_bulk,
                                           frames=record is not None and record.frame_every > 0)
    d = run_attributes(st)
    return {k: d[k] for k in ("integrator", "dt", "drag", "tolerance", "dt_max", "skin", "local_steps") if k in d}


def _start(task: Task, overwrite: bool, resume: bool = False):
    from simcore import protocols, stress

    os.makedirs(os.path.dirname(os.path.abspath(task.path)), exist_ok=True)
    fn = getattr(stress if task.protocol in STRESS else protocols, PROTOCOLS[task.protocol])
    extra = {"resume": resume} if task.protocol == "stress-ramp" else {}
    fn(task.path, task.params, task.settings, overwrite=overwrite, **dict(task.options), **extra)


def _print_progress(k: int, total: int, res: TaskResult, stream=None) -> None:
    stream = stream or sys.stdout
    line = f"[{k}/{total}] {res.name}: {res.status} ({res.wall_s:.1f} s"
    line += f", {res.worker})" if res.worker else ")"
    if res.error:
        line += " " + res.error.splitlines()[0]
    print(line, file=stream, flush=True)


def run_sweep(tasks: Sequence[Task], *, scheduler: str | None = None, workers: int | None = None,
              progress: Callable[[int, int, TaskResult], None] | bool = True) -> list[TaskResult]:
    """Run every task; results in the order of ``tasks``.

    Parameters
    ----------
    tasks : sequence of Task
    scheduler : None, "serial" or str
        None: a LocalCluster started here (``workers`` processes, one thread each), closed
        at the end; ``"serial"``: in this process, in order; otherwise the address of a
        running Dask scheduler.
    workers : int, optional
        Worker processes of the LocalCluster (default ``os.cpu_count()``, at most the number
        of tasks).
    progress : bool or callable
        True: one line per finished task on stdout; a callable ``(k, total, result)``; False:
        silent.

    Returns
    -------
    list of TaskResult
    """
    tasks = list(tasks)
    names = [t.name for t in tasks]
    if len(set(names)) != len(names):
        raise ValueError("task names must be unique within a sweep")
    paths = [os.path.abspath(t.path) for t in tasks]
    if len(set(paths)) != len(paths):
        raise ValueError("two tasks write the same run file")
    if progress is True:
        report = _print_progress
    elif progress is False or progress is None:
        def report(k, total, res):
            return None
    else:
        report = progress
    total = len(tasks)
    if total == 0:
        return []
    if scheduler == "serial":
        out = []
        for k, t in enumerate(tasks, 1):
            r = run_task(t)
            report(k, total, r)
            out.append(r)
        return out
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler is None:
        n = workers or os.cpu_count() or 1
        n = max(1, min(int(n), total))
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":0")
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        futures = [client.submit(run_task, t, key=f"bubble-task-{i}-{t.name}", pure=False)
                   for i, t in enumerate(tasks)]
        index = {f.key: i for i, f in enumerate(futures)}
        results: list[TaskResult | None] = [None] * total
        for k, fut in enumerate(as_completed(futures), 1):
            i = index[fut.key]
            try:
                r = fut.result()
            except Exception as exc:  # the worker died (memory, signal): report, keep going
                r = TaskResult(tasks[i].name, tasks[i].path, "failed", float("nan"),
                               error=f"{type(exc).__name__}: {exc}")
            results[i] = r
            report(k, total, r)
        return results  # type: ignore[return-value]
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def summarize(results: Sequence[TaskResult]) -> str:
    """One line: counts per status and the summed worker time."""
    from collections import Counter

    c = Counter(r.status for r in results)
    cpu = sum(r.wall_s for r in results if r.wall_s == r.wall_s)
    parts = ", ".join(f"{v} {k}" for k, v in sorted(c.items()))
    return f"{len(results)} tasks: {parts}; {cpu:.1f} s of worker time"
