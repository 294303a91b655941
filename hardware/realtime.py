"""Real-time setup of the 40 Hz processes: scheduling class, CPU affinity, garbage collection (Sec. IV-A1).

The paper's controller runs at f = 40 Hz on an on-board i7-4700EQ (Sec. IV-A1); its deadline is
one period, 1/f = 25 ms (what a "deadline miss" is: :mod:`hardware.safety`). On a shared machine
three things put a 40 Hz step late that have nothing to do with its own work, and this module
removes them where the operating system permits:

* **other processes** (other work, the learning experiments of others, even at ``nice 19``, and
  the emulator on the same 2 cores): ``SCHED_FIFO`` priority for the controller and for the robot
  (emulator or driver) makes the kernel run them as soon as they are runnable. Fallback chain, each
  step reported in one log line: ``SCHED_FIFO`` -> ``nice(-10)`` -> unchanged. The kernel's RT
  throttling (``/proc/sys/kernel/sched_rt_runtime_us``, 95 % by default) still leaves other
  processes 5 % of each CPU, so a runaway real-time process cannot lock the machine up;
* **the kernel's reserve for normal tasks**: a SCHED_FIFO thread that computes for more than
  0.95 s without sleeping is stopped for ~50 ms (RT throttling; since Linux 6.12 the "fair
  server"). The refit between trials is such work, so :class:`TrialPriority` keeps SCHED_FIFO to
  the trials and runs the work between them at the normal policy;
* **moving between CPUs**: optional affinity (``os.sched_setaffinity``), the robot on one CPU and
  the controller on another, so that neither waits for the other;
* **the garbage collector**: a full (generation 2) collection of the learning process took 32-480 ms
  on this machine (measured with ``gc.callbacks`` during ``eed learn --robot``). :class:`TrialGC`
  collects and freezes the heap when a trial starts and disables automatic collection while it
  runs; collection is re-enabled when the trial ends (model fitting runs between trials).
  Reference counting still frees everything that is not in a reference cycle;
* **helper threads holding the GIL** (the trial-log writer, the partial.npz writer, a viewer):
  a helper at the normal priority can be preempted, by any other process, while it holds the
  interpreter lock, and the loop then waits for it however high its own priority (priority
  inversion); a helper that inherited the loop's SCHED_FIFO priority is worse, since the loop
  cannot preempt an equal-priority thread at all. :func:`enter_realtime` therefore puts every
  other thread of the process, and (through ``threading.setprofile``) every thread started later,
  at ``SCHED_FIFO`` ``helper_offset`` below the loop on the loop's CPUs: the loop preempts them the
  moment it is runnable, and nothing outside the process preempts them while they hold the lock.
  The lock's switch interval drops from 5 ms to ``switch_interval``, which bounds how long the
  loop waits for a helper to hand the lock over (between two bytecodes of the helper; a long C
  call that holds the lock still delays it, so helpers keep their C calls short).
"""

from __future__ import annotations

import contextlib
import gc
import math
import os
import sys
from dataclasses import dataclass

from eed.params import param


@dataclass(frozen=True)
class RealtimeParams:
    """Scheduling of the two 40 Hz processes (none of it is in the paper: chosen here)."""

    robot_priority: int = param(
        30, "-", "-", "chosen here: SCHED_FIFO priority of the robot side (emulator or driver), above "
        "the controller's, as a driver's I/O thread would be")
    controller_priority: int = param(
        20, "-", "-", "chosen here: SCHED_FIFO priority of the controller (eed learn --robot)")
    nice_fallback: int = param(
        -10, "-", "-", "chosen here: nice value when SCHED_FIFO is not permitted")
    helper_offset: int = param(
        10, "-", "-", "chosen here: the process's helper threads run SCHED_FIFO this far below its "
        "loop (never below 1)")
    switch_interval: float = param(
        0.0005, "s", "-", "chosen here: sys.setswitchinterval of a real-time process (Python's "
        "default 5 ms is a fifth of the 25 ms period)")
    plan_reserve: float = param(
        0.003, "-", "s", "chosen here: the ahead plan of a step must end this long before "
        "the next frame is due (its arrival + 1/f), for the rest of the cycle (returning from the "
        "agent, the step's bookkeeping); HardwareEnv.plan_until")
    lock_memory: bool = param(
        False, "-", "-", "chosen here (measured, hardware/README.md): a real-time process may lock "
        "its pages in RAM (mlockall, real-time Linux practice) so that no step waits for an evicted "
        "page; off, because on this VM the loop had no major faults without it and with it the "
        "step starting the partial-log flush was late; EED_HW_MLOCK=1 on")


@dataclass(frozen=True)
class RealtimeStatus:
    """What :func:`enter_realtime` obtained: the scheduling policy (``"SCHED_FIFO"``, ``"nice"``,
    ``"none"``), its priority or nice value, the CPUs the process may run on, and a message."""

    policy: str
    level: int
    cpus: tuple[int, ...]
    message: str
    memory_locked: bool = False

    def as_dict(self) -> dict:
        return {"policy": self.policy, "level": self.level, "cpus": list(self.cpus),
                "message": self.message, "memory_locked": self.memory_locked}


MCL_CURRENT, MCL_FUTURE = 1, 2
"""``mlockall`` flags (Linux, <sys/mman.h>)."""


def lock_memory() -> str | None:
    """Lock every page of this process, present and future, in RAM (``mlockall(MCL_CURRENT |
    MCL_FUTURE)``); None on success, else why not. Without it the kernel may evict the pages of the
    interpreter's and the libraries' code and data that a step touches (this project's VM pages out
    cold pages: DAMON's ``pageout`` scheme), and a step that touches one waits for the disk."""
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            return os.strerror(ctypes.get_errno())
    except (OSError, AttributeError) as exc:
        return str(exc)
    return None


def env_flag(name: str, default: bool) -> bool:
    """An on/off environment variable of the hardware layer: unset or empty -> ``default``; ``0``,
    ``no``, ``off``, ``false`` (any case) -> False; anything else -> True."""
    value = (os.environ.get(name) or "").strip().lower()
    if not value:
        return default
    return value not in ("0", "no", "off", "false")


def memory_lock_from_environment(default: bool = RealtimeParams().lock_memory) -> bool:
    """``EED_HW_MLOCK`` (0 / 1) or the default."""
    return env_flag("EED_HW_MLOCK", default)


def thread_faults() -> tuple[int, int]:
    """(major, minor) page faults of the calling thread since it started (``getrusage(RUSAGE_THREAD)``;
    (0, 0) where unavailable). A major fault waited for a page to be read in."""
    import resource

    try:
        r = resource.getrusage(resource.RUSAGE_THREAD)
        return int(r.ru_majflt), int(r.ru_minflt)
    except (AttributeError, OSError, ValueError):
        return 0, 0


def parse_cpus(spec: str | None) -> tuple[int, ...] | None:
    """``"1"`` or ``"0,1"`` -> (1,) / (0, 1); None or ``""`` -> None (keep the current affinity).
    Raises ValueError for anything else, and for CPUs this machine does not have."""
    if spec is None or spec.strip() == "":
        return None
    try:
        cpus = tuple(sorted({int(part) for part in spec.split(",")}))
    except ValueError:
        raise ValueError(f"CPU list must be comma-separated integers, got {spec!r}") from None
    n = os.cpu_count() or 1
    if any(c < 0 or c >= n for c in cpus):
        raise ValueError(f"CPU list {spec!r} names a CPU outside 0..{n - 1}")
    return cpus


def enter_realtime(priority: int, cpus: tuple[int, ...] | None = None,
                   nice_fallback: int = RealtimeParams().nice_fallback, log=print,
                   lock: bool | None = None) -> RealtimeStatus:
    """Give this process ``SCHED_FIFO`` at ``priority`` (1-99), else ``nice(nice_fallback)``, else
    nothing; pin it to ``cpus`` if given; with SCHED_FIFO, lock its memory (:func:`lock_memory`)
    when ``lock`` is True (None: :func:`memory_lock_from_environment`, off by default). Never
    raises for a refusal: each refusal is reported in the one line passed to ``log`` (default
    ``print``; None = silent) and in the returned status."""
    notes = []
    if cpus is not None:
        try:
            os.sched_setaffinity(0, cpus)
        except (AttributeError, OSError) as exc:
            notes.append(f"affinity {list(cpus)} refused ({exc})")
    try:
        current = tuple(sorted(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        current = tuple(range(os.cpu_count() or 1))
    policy, level = "none", 0
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
        policy, level = "SCHED_FIFO", int(priority)
    except (AttributeError, OSError) as exc:
        notes.append(f"SCHED_FIFO {priority} refused ({exc})")
        try:
            now = os.nice(0)
            os.nice(nice_fallback - now)
            policy, level = "nice", os.nice(0)
        except OSError as exc2:
            notes.append(f"nice {nice_fallback} refused ({exc2}); running at the normal priority")
            policy, level = "none", os.nice(0)
    if policy == "SCHED_FIFO":
        helpers = lower_helper_threads(helper_priority(level), current)
        if helpers:
            notes.append(f"{helpers} helper thread(s) at SCHED_FIFO {helper_priority(level)}")
        sys.setswitchinterval(RealtimeParams().switch_interval)
    locked = False
    if policy == "SCHED_FIFO" and (memory_lock_from_environment() if lock is None else lock):
        why = lock_memory()
        locked = why is None
        notes.append("memory locked" if locked else f"mlockall refused ({why})")
    message = f"real-time: {policy} {level} on CPUs {list(current)}" + (
        "; " + "; ".join(notes) if notes else "")
    if log is not None:
        log(message, file=sys.stderr, flush=True) if log is print else log(message)
    return RealtimeStatus(policy=policy, level=level, cpus=current, message=message, memory_locked=locked)


def helper_priority(loop_priority: int, offset: int = RealtimeParams().helper_offset) -> int:
    """SCHED_FIFO priority of the helper threads of a loop at ``loop_priority``: ``offset`` below
    it, never below 1 (the lowest real-time priority) and always below the loop when it can be."""
    return max(1, min(int(loop_priority) - int(offset), int(loop_priority) - 1))


def _set_thread(tid: int, priority: int, cpus: tuple[int, ...] | None) -> bool:
    """SCHED_FIFO ``priority`` (and affinity ``cpus``) for the thread ``tid`` (0 = the caller);
    False when refused (the thread keeps its scheduling)."""
    try:
        if cpus is not None:
            os.sched_setaffinity(tid, cpus)
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(int(priority)))
        return True
    except (AttributeError, OSError):
        return False


def lower_helper_threads(priority: int, cpus: tuple[int, ...] | None) -> int:
    """Put every thread of this process except the caller at SCHED_FIFO ``priority`` on ``cpus``,
    now and (through ``threading.setprofile``) for every thread started from now on; returns how
    many running threads were set. Linux schedules threads one by one: ``os.sched_setscheduler``
    takes a thread id (``Thread.native_id``)."""
    import threading

    me = threading.get_ident()
    count = 0
    for thread in threading.enumerate():
        if thread.ident == me or thread.native_id is None or not thread.is_alive():
            continue
        count += _set_thread(thread.native_id, priority, cpus)

    def at_thread_start(frame, event, arg):  # runs once, in the new thread, before its run()
        sys.setprofile(None)
        _set_thread(0, priority, cpus)

    threading.setprofile(at_thread_start)
    return count


def controller_cpus() -> tuple[int, ...] | None:
    """Default CPU of the controller: CPU 0 when the machine has 2 or more (the robot gets the
    last, :func:`robot_cpus`); None (no pinning) on a single CPU."""
    n = os.cpu_count() or 1
    return (0,) if n >= 2 else None


def robot_cpus() -> tuple[int, ...] | None:
    """Default CPU of the emulated robot: the last CPU when there are 2 or more, else None."""
    n = os.cpu_count() or 1
    return (n - 1,) if n >= 2 else None


class TrialGC:
    """Garbage collection outside the 40 Hz loop: :meth:`begin` (trial start) runs a full
    collection, freezes the surviving heap (``gc.freeze``: later collections skip it) and disables
    automatic collection; :meth:`end` (trial end, or close) re-enables it. ``pauses`` counts the
    collections that ran while a trial was active anyway (e.g. an explicit ``gc.collect()``)."""

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled
        self.active = False
        self.collected = 0
        self._was_enabled = gc.isenabled()

    def begin(self) -> None:
        if not self.enabled:
            return
        if not self.active:
            self._was_enabled = gc.isenabled()
        self.collected += gc.collect()
        gc.freeze()
        gc.disable()
        self.active = True

    def end(self) -> None:
        if not self.active:
            return
        gc.unfreeze()
        if self._was_enabled:
            gc.enable()
        self.active = False


class TrialPriority:
    """SCHED_FIFO only while a trial runs: :meth:`end` (trial end) puts the calling thread (the
    loop's) back on the normal policy, :meth:`begin` (the next trial's start) gives it its
    real-time priority again. The work between trials, the model refit above all, then runs as
    ordinary work.

    Why (measured, hardware/README.md): the kernel keeps 5 % of each CPU for the normal tasks
    (``sched_rt_runtime_us`` = 950 000 of ``sched_rt_period_us`` = 1 000 000; since Linux 6.12 a
    "fair server" does it): a SCHED_FIFO thread that computes for more than 0.95 s without sleeping,
    as a refit on the loop's thread does, is stopped for ~50 ms while the normal tasks of its CPU
    (kernel workers, the softirq thread that delivers its packets) catch up -- a probe here saw a
    49.6 ms gap in a tight FIFO loop. (It was suspected behind the late first steps of the first
    trial, but was not their cause: the stall watch, FIFO on the same CPU, never paused then.
    The cause was the stall watch's own start-up at the loop's
    priority, see :func:`normal_policy`.) ``status`` is what :func:`enter_realtime` obtained: anything but SCHED_FIFO makes
    this a no-op. ``setscheduler`` is ``os.sched_setscheduler`` (a stand-in in tests); a refusal
    is counted in ``refused``, never raised."""

    def __init__(self, status: RealtimeStatus | None, setscheduler=None) -> None:
        self.status = status
        self.enabled = status is not None and status.policy == "SCHED_FIFO"
        self.active = self.enabled  # enter_realtime has just given the loop SCHED_FIFO
        self._set = setscheduler if setscheduler is not None else os.sched_setscheduler
        self.switches = 0
        self.refused = 0

    def _switch(self, policy: int, priority: int, active: bool) -> None:
        try:
            self._set(0, policy, os.sched_param(priority))
        except (AttributeError, OSError):
            self.refused += 1
            return
        self.active = active
        self.switches += 1

    def begin(self) -> None:
        if self.enabled and not self.active:
            self._switch(os.SCHED_FIFO, self.status.level, True)

    def end(self) -> None:
        if self.enabled and self.active:
            self._switch(os.SCHED_OTHER, 0, False)


@contextlib.contextmanager
def normal_policy(getscheduler=None, getparam=None, setscheduler=None):
    """Run the body with the calling thread on the normal policy (SCHED_OTHER), then give it back
    its real-time policy and priority. For starting a process from the loop's thread: a child
    inherits the policy and CPU affinity of the thread that forks it, and would otherwise run its
    whole start-up (the interpreter and numpy: 0.3-0.45 s of CPU for the stall watch here) at the
    loop's SCHED_FIFO priority on the loop's CPU, where a thread of equal priority waits until it
    sleeps (measured without it: the first trial's first steps waited 12-70 ms on the run queue).
    Not real-time, or refused: the body runs as it is. The three
    arguments are ``os.sched_getscheduler``, ``os.sched_getparam``, ``os.sched_setscheduler``
    (stand-ins in tests)."""
    get = getscheduler if getscheduler is not None else os.sched_getscheduler
    get_param = getparam if getparam is not None else os.sched_getparam
    put = setscheduler if setscheduler is not None else os.sched_setscheduler
    try:
        policy, param = get(0), get_param(0)
    except (AttributeError, OSError):
        policy = param = None
    realtime = policy in (getattr(os, "SCHED_FIFO", -1), getattr(os, "SCHED_RR", -1))
    if realtime:
        try:
            put(0, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            realtime = False
    try:
        yield
    finally:
        if realtime:
            try:
                put(0, policy, param)
            except OSError:
                pass


class StealClock:
    """Time the hypervisor took from this virtual machine's CPUs ("steal", the 8th value of a
    ``cpuN`` line of ``/proc/stat``, in USER_HZ = 100 ticks/s), summed over ``cpus`` (default: the
    CPUs this process may run on). A guest cannot prevent steal: when the host deschedules a vCPU,
    even a SCHED_FIFO thread on it stops, and ``time.thread_time`` counts the gap as CPU time
    (measured here: a fixed 0.33 ms computation at SCHED_FIFO took 80 ms once, as /proc/stat's
    steal of its CPU rose by 8 ticks). Logged per control step so that late steps can be told
    apart from slow code. ``read()`` costs ~0.14 ms; it returns seconds, or NaN when unavailable."""

    TICK = 0.01

    def __init__(self, cpus: tuple[int, ...] | None = None, path: str = "/proc/stat") -> None:
        if cpus is None:
            try:
                cpus = tuple(sorted(os.sched_getaffinity(0)))
            except (AttributeError, OSError):
                cpus = ()
        self.names = {f"cpu{c}".encode() for c in cpus}
        try:
            self._fd: int | None = os.open(path, os.O_RDONLY)
        except OSError:
            self._fd = None

    @property
    def available(self) -> bool:
        return self._fd is not None and bool(self.names)

    def read(self) -> float:
        if not self.available:
            return math.nan
        try:
            data = os.pread(self._fd, 1 << 16, 0)
        except OSError:
            return math.nan
        return parse_steal(data, self.names) * self.TICK

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


class ThreadSchedClock:
    """The scheduler's account of one thread (``/proc/self/task/TID/schedstat``, the thread that
    creates the clock): ``read() -> (cpu_s, runq_s)``, the time it has run on a CPU and the time it
    has waited on a run queue, runnable but not running (preempted, or waiting for a CPU), since it
    started. Logged per control step, these tell a late step's cause apart: its own work (cpu), other
    tasks on its CPU (runq), or neither: blocked (for the interpreter lock, or I/O). (NaN, NaN) when
    unavailable; ``read()`` costs a few microseconds."""

    def __init__(self) -> None:
        import threading

        try:
            self._fd: int | None = os.open(f"/proc/self/task/{threading.get_native_id()}/schedstat", os.O_RDONLY)
        except (OSError, AttributeError):
            self._fd = None

    def read(self) -> tuple[float, float]:
        if self._fd is None:
            return math.nan, math.nan
        try:
            fields = os.pread(self._fd, 256, 0).split()
            return int(fields[0]) * 1e-9, int(fields[1]) * 1e-9
        except (OSError, IndexError, ValueError):
            return math.nan, math.nan

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def parse_steal(data: bytes, names: set[bytes]) -> int:
    """Sum of the steal ticks (8th number) of the ``cpuN`` lines of ``/proc/stat`` named in ``names``."""
    total = 0
    for line in data.split(b"\n"):
        fields = line.split()
        if fields and fields[0] in names and len(fields) > 8:
            total += int(fields[8])
    return total
