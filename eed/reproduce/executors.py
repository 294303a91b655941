"""Where the attempts of a sweep run (issue 9: sweeps scale out on an existing engine).

An executor has one method, ``map(fn, args_list, on_done=None) -> list`` that calls ``fn(*args)`` for
every tuple in ``args_list`` and returns the outcomes *in the order of* ``args_list``; ``on_done(i,
outcome)``, when given, is called in this process as each call finishes, in the order they finish
(the sweep's progress lines). An outcome is ``{"ok": True, "value": ...}`` or ``{"ok": False,
"error": "<traceback>"}``: one failing attempt never loses the others (it is reported, and re-run
next time since its run directory is unfinished).

* :class:`LocalExecutor` -- a ``concurrent.futures.ProcessPoolExecutor`` with ``workers`` processes
  (``workers == 1``: in this process, no pool; what the tests use).
* :class:`RayExecutor` -- one Ray task per call on the cluster at ``address`` (``ray`` is an optional
  extra, ``pip install eed[ray]``; imported only here, lazily). Run directories must live on a
  filesystem every node sees (the tasks write them).

``fn`` must be a module-level function (picklable); its arguments plain data (strings, numbers).
"""

from __future__ import annotations

import concurrent.futures
import traceback
from typing import Any, Callable, Protocol, Sequence


OnDone = Callable[[int, dict], None]
"""``on_done(index into args_list, outcome)``."""


class Executor(Protocol):
    def map(self, fn: Callable, args_list: Sequence[tuple], on_done: OnDone | None = None) -> list[dict]: ...


def safe_call(fn: Callable, args: tuple) -> dict:
    """``fn(*args)`` as an outcome dict (never raises, except KeyboardInterrupt)."""
    try:
        return {"ok": True, "value": fn(*args)}
    except Exception:  # noqa: BLE001 - reported to the caller with its traceback
        return {"ok": False, "error": traceback.format_exc()}


class LocalExecutor:
    """A local process pool (``workers`` >= 1)."""

    def __init__(self, workers: int = 2):
        if int(workers) < 1:
            raise ValueError(f"--workers must be >= 1, got {workers}")
        self.workers = int(workers)

    def map(self, fn: Callable, args_list: Sequence[tuple], on_done: OnDone | None = None) -> list[dict]:
        args_list = list(args_list)
        report = on_done or (lambda i, o: None)
        if self.workers == 1 or len(args_list) <= 1:
            out = []
            for i, a in enumerate(args_list):
                out.append(safe_call(fn, a))
                report(i, out[-1])
            return out
        out: list[dict | None] = [None] * len(args_list)
        with concurrent.futures.ProcessPoolExecutor(max_workers=min(self.workers, len(args_list))) as pool:
            futures = {pool.submit(safe_call, fn, a): i for i, a in enumerate(args_list)}
            for f in concurrent.futures.as_completed(futures):
                i = futures[f]
                try:
                    out[i] = f.result()
                except Exception:  # noqa: BLE001 - a worker process died (e.g. killed)
                    out[i] = {"ok": False, "error": traceback.format_exc()}
                report(i, out[i])
        return out


RAY_MISSING = ("eed reproduce --executor ray needs Ray, an optional extra that is not installed: "
               "pip install 'eed[ray]' (or pip install ray), then start or join a cluster "
               "(ray start --head) and pass --address HOST:PORT")


class RayExecutor:
    """One Ray task per call, at most ``workers`` in flight (all at once when None). ``address`` None
    starts a local Ray instance for the sweep. ``ray_module`` replaces ``import ray`` (tests pass a
    fake with the same small interface: ``init(address=..., ignore_reinit_error=True)``, ``remote(fn)``
    returning an object whose ``.options(num_cpus=..).remote(*args)`` returns a hashable reference,
    ``wait(refs, num_returns=1) -> (done, rest)`` and ``get(ref)``); ``tests/reproduce`` also runs a
    small sweep on a real local instance when Ray is installed."""

    def __init__(self, address: str | None = None, workers: int | None = None, ray_module: Any = None,
                 num_cpus_per_task: float = 1.0):
        if ray_module is None:
            try:
                import ray as ray_module  # noqa: PLC0415 - optional extra, imported lazily
            except ImportError as exc:
                raise RuntimeError(RAY_MISSING) from exc
        self.ray = ray_module
        self.address = address
        self.workers = workers
        self.num_cpus_per_task = num_cpus_per_task
        self._started = False

    def _start(self) -> None:
        if not self._started:
            self.ray.init(address=self.address, ignore_reinit_error=True)
            self._started = True

    def map(self, fn: Callable, args_list: Sequence[tuple], on_done: OnDone | None = None) -> list[dict]:
        args_list = list(args_list)
        if not args_list:
            return []
        self._start()
        task = self.ray.remote(safe_call).options(num_cpus=self.num_cpus_per_task)
        # at most ``workers`` tasks in flight when given (a polite share of a shared cluster); a new
        # one starts as soon as any finishes, so one long attempt does not hold back the others
        limit = len(args_list) if not self.workers else int(self.workers)
        out: list[dict | None] = [None] * len(args_list)
        waiting = iter(enumerate(args_list))
        pending: dict[Any, int] = {}

        def top_up() -> None:
            while len(pending) < limit:
                item = next(waiting, None)
                if item is None:
                    return
                pending[task.remote(fn, item[1])] = item[0]

        top_up()
        while pending:
            done, _ = self.ray.wait(list(pending), num_returns=1)
            for ref in done:
                i = pending.pop(ref)
                try:
                    out[i] = self.ray.get(ref)
                except Exception:  # noqa: BLE001 - the task's worker died (e.g. killed, node lost)
                    out[i] = {"ok": False, "error": traceback.format_exc()}
                if on_done is not None:
                    on_done(i, out[i])
            top_up()
        return out


def make_executor(kind: str, address: str | None = None, workers: int = 2) -> Executor:
    """``local`` (default) or ``ray``."""
    if kind == "local":
        return LocalExecutor(workers)
    if kind == "ray":
        return RayExecutor(address, workers)
    raise ValueError(f"--executor must be local or ray, got {kind!r}")
