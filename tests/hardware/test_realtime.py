"""Real-time setup (priority fallback, affinity, GC outside trials, steal), and the one definition of
a deadline miss: latency from a frame's arrival, frames never answered, commands sent before the plan."""

import gc
import math
import os
import socket
import struct
import time
import weakref

import numpy as np
import pytest

from hardware import protocol as P
from hardware import realtime as R
from hardware.emulator import Emulator, StandInDynamics
from hardware.learning import HardwareEnv
from hardware.local import InProcessRobot
from hardware.log import TrialLog, read_log, summary
from hardware.safety import SafeRobot, SafetyParams, is_deadline_miss
from hardware.udp_robot import UdpRobot, kernel_arrival
from tests.hardware.hw_strategies import make_frame


# --- scheduling: SCHED_FIFO -> nice -> unchanged, each refusal reported ------------------------------

def _refuse(*_a, **_k):
    raise PermissionError(1, "Operation not permitted")


def test_enter_realtime_uses_sched_fifo_when_permitted(monkeypatch):
    calls = []
    monkeypatch.setattr(R.os, "sched_setscheduler", lambda pid, pol, prm: calls.append((pid, pol, prm.sched_priority)))
    monkeypatch.setattr(R.os, "sched_setaffinity", lambda pid, cpus: calls.append(("aff", tuple(cpus))))
    monkeypatch.setattr(R.os, "sched_getaffinity", lambda pid: {0})
    helpers, intervals = [], []
    monkeypatch.setattr(R, "lower_helper_threads", lambda prio, cpus: helpers.append((prio, cpus)) or 2)
    monkeypatch.setattr(R.sys, "setswitchinterval", intervals.append)
    locks = []
    monkeypatch.setattr(R, "lock_memory", lambda: locks.append(1))  # None: locked
    monkeypatch.setenv("EED_HW_MLOCK", "1")
    lines = []
    st = R.enter_realtime(20, cpus=(0,), log=lines.append)
    assert st.policy == "SCHED_FIFO" and st.level == 20 and st.cpus == (0,)
    assert calls == [("aff", (0,)), (0, os.SCHED_FIFO, 20)]
    assert helpers == [(10, (0,))] and intervals == [R.RealtimeParams().switch_interval]
    assert lines == ["real-time: SCHED_FIFO 20 on CPUs [0]; 2 helper thread(s) at SCHED_FIFO 10; memory locked"]
    assert locks == [1] and st.memory_locked and st.as_dict()["memory_locked"] is True
    # EED_HW_MLOCK=0 (or lock=False) leaves memory as it is; a refusal is reported, not raised
    monkeypatch.setenv("EED_HW_MLOCK", "0")
    assert not R.enter_realtime(20, log=None).memory_locked and locks == [1]
    monkeypatch.delenv("EED_HW_MLOCK")  # off by default (RealtimeParams.lock_memory)
    assert not R.enter_realtime(20, log=None).memory_locked and locks == [1]
    assert not R.enter_realtime(20, log=None, lock=False).memory_locked and locks == [1]
    assert R.enter_realtime(20, log=None, lock=True).memory_locked and locks == [1, 1]
    monkeypatch.setattr(R, "lock_memory", lambda: "Operation not permitted")
    lines.clear()
    st = R.enter_realtime(20, log=lines.append, lock=True)
    assert not st.memory_locked and "mlockall refused (Operation not permitted)" in lines[0]


def test_lock_memory_locks_the_pages_of_a_process():
    import subprocess
    import sys

    code = ("from hardware.realtime import lock_memory; why = lock_memory(); "
            "kb = [int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmLck')][0]; "
            "print(why, kb)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                         check=True).stdout.split()
    if out[0] == "None":
        assert int(out[-1]) > 10_000  # kB: the interpreter's pages at least
    else:  # not permitted here (no CAP_IPC_LOCK, low RLIMIT_MEMLOCK): a reason, and nothing locked
        assert int(out[-1]) == 0 and len(out) > 2


@pytest.mark.parametrize("value, default, expected", [
    (None, True, True), (None, False, False), ("", True, True), (" ", False, False),
    ("0", True, False), ("False", True, False), ("OFF", True, False), ("no", True, False),
    ("1", False, True), ("yes", False, True), ("True", False, True)])
def test_env_flags_of_the_hardware_layer_share_one_rule(monkeypatch, value, default, expected):
    for name, read in (("EED_HW_MLOCK", lambda: R.memory_lock_from_environment(default)),
                       ("EED_X_TEST", lambda: R.env_flag("EED_X_TEST", default))):
        if value is None:
            monkeypatch.delenv(name, raising=False)
        else:
            monkeypatch.setenv(name, value)
        assert read() is expected
    from hardware.learning import realtime_from_environment, stallwatch_from_environment
    for name, read in (("EED_HW_REALTIME", realtime_from_environment), ("EED_HW_STALLWATCH", stallwatch_from_environment)):
        if value is None:
            monkeypatch.delenv(name, raising=False)
        else:
            monkeypatch.setenv(name, value)
        assert read() is (expected if value not in (None, "", " ") else True)


def test_thread_faults_count_the_calling_threads_faults():
    import mmap

    major, minor = R.thread_faults()
    # 4 MB of fresh anonymous pages, each touched once: minor faults in this thread (a numpy array
    # of that size may come from heap pages an earlier test already touched: malloc's mmap threshold
    # grows after large frees, which made this test flaky)
    block = mmap.mmap(-1, 4_000_000)
    for i in range(0, 4_000_000, mmap.PAGESIZE):
        block[i] = 1
    major2, minor2 = R.thread_faults()
    block.close()
    assert major2 >= major and minor2 - minor >= 100


def test_helper_priority_stays_below_the_loop_and_at_least_one():
    assert R.helper_priority(20) == 10 and R.helper_priority(30) == 20
    assert R.helper_priority(5) == 1 and R.helper_priority(2) == 1 and R.helper_priority(1) == 1


def test_helper_threads_running_and_started_later_go_below_the_loop(monkeypatch):
    import threading

    calls = []
    monkeypatch.setattr(R.os, "sched_setscheduler", lambda tid, pol, prm: calls.append((tid, pol, prm.sched_priority)))
    monkeypatch.setattr(R.os, "sched_setaffinity", lambda tid, cpus: calls.append(("aff", tid, tuple(cpus))))
    go = threading.Event()
    running = threading.Thread(target=go.wait, daemon=True)
    running.start()
    try:
        n = R.lower_helper_threads(10, (0,))
        assert n >= 1
        assert ("aff", running.native_id, (0,)) in calls and (running.native_id, os.SCHED_FIFO, 10) in calls
        tids = [c[1] if c[0] == "aff" else c[0] for c in calls]
        assert threading.get_native_id() not in tids  # never the caller
        calls.clear()
        later = threading.Thread(target=lambda: None)
        later.start()
        later.join()
        assert calls == [("aff", 0, (0,)), (0, os.SCHED_FIFO, 10)]  # set in the new thread itself
        calls.clear()
        monkeypatch.setattr(R.os, "sched_setscheduler", _refuse)
        refused = threading.Thread(target=lambda: None)
        refused.start()
        refused.join()  # a refusal leaves the thread as it is and does not raise
    finally:
        threading.setprofile(None)
        go.set()


def test_enter_realtime_falls_back_to_nice_then_to_nothing_and_says_so(monkeypatch):
    monkeypatch.setattr(R.os, "sched_setscheduler", _refuse)
    niceness = [0]

    def nice(inc):
        niceness[0] += inc
        return niceness[0]

    monkeypatch.setattr(R.os, "nice", nice)
    lines = []
    st = R.enter_realtime(20, nice_fallback=-10, log=lines.append)
    assert (st.policy, st.level) == ("nice", -10) and niceness[0] == -10
    assert len(lines) == 1 and "SCHED_FIFO 20 refused" in lines[0] and lines[0].startswith("real-time: nice -10")

    def nice_refused(inc):
        if inc != 0:
            raise PermissionError(1, "Operation not permitted")
        return 0

    monkeypatch.setattr(R.os, "nice", nice_refused)
    monkeypatch.setattr(R.os, "sched_setaffinity", _refuse)
    lines.clear()
    st = R.enter_realtime(20, cpus=(0,), log=lines.append)
    assert (st.policy, st.level) == ("none", 0)
    assert len(lines) == 1
    for part in ("affinity [0] refused", "SCHED_FIFO 20 refused", "nice -10 refused", "normal priority"):
        assert part in lines[0]
    assert st.as_dict()["policy"] == "none"


def test_cpu_lists_are_checked():
    assert R.parse_cpus(None) is None and R.parse_cpus(" ") is None
    assert R.parse_cpus("0") == (0,)
    assert R.parse_cpus(f"{os.cpu_count() - 1},0") == tuple(sorted({0, os.cpu_count() - 1}))
    with pytest.raises(ValueError, match="integers"):
        R.parse_cpus("a,b")
    with pytest.raises(ValueError, match="outside"):
        R.parse_cpus(str(os.cpu_count()))
    if os.cpu_count() >= 2:
        assert R.controller_cpus() == (0,) and R.robot_cpus() == (os.cpu_count() - 1,)


# --- garbage collection outside the 40 Hz loop ------------------------------------------------------

class _Cycle:
    pass


def test_trial_gc_disables_collection_during_a_trial_and_collects_at_the_next_start():
    was = gc.isenabled()
    tgc = R.TrialGC()
    try:
        tgc.begin()
        assert not gc.isenabled() and tgc.active
        a = _Cycle()
        a.self = a                       # a reference cycle: only the collector frees it
        alive = weakref.ref(a)
        del a
        for _ in range(20_000):          # allocations that would trigger automatic collections
            [object() for _ in range(3)]
        assert alive() is not None       # no collection ran inside the "trial"
        tgc.end()
        assert gc.isenabled() == was and not tgc.active
        tgc.begin()                      # the next trial starts with a full collection
        assert alive() is None and tgc.collected >= 1
    finally:
        tgc.end()
    assert gc.isenabled() == was
    off = R.TrialGC(enabled=False)
    off.begin()
    assert gc.isenabled() == was and not off.active


# --- real-time priority during trials only -----------------------------------------------------

def _fifo_status(level=20):
    return R.RealtimeStatus(policy="SCHED_FIFO", level=level, cpus=(0,), message="test")


def test_trial_priority_drops_sched_fifo_between_trials_and_restores_it_at_the_next_start():
    calls = []
    pr = R.TrialPriority(_fifo_status(23), setscheduler=lambda tid, pol, par: calls.append(
        (tid, pol, par.sched_priority)))
    assert pr.active                     # enter_realtime has just given the loop SCHED_FIFO
    pr.begin()                           # the first trial: nothing to do
    assert calls == []
    pr.end()
    pr.end()                             # twice (end_trial, then close): one switch
    assert calls == [(0, os.SCHED_OTHER, 0)] and not pr.active
    pr.begin()
    assert calls[-1] == (0, os.SCHED_FIFO, 23) and pr.active and pr.switches == 2


def test_trial_priority_is_a_no_op_without_sched_fifo_and_counts_refusals():
    calls = []
    for status in (None, R.RealtimeStatus(policy="nice", level=-10, cpus=(0,), message="")):
        pr = R.TrialPriority(status, setscheduler=lambda *a: calls.append(a))
        pr.end(); pr.begin()
        assert not pr.enabled
    assert calls == []
    pr = R.TrialPriority(_fifo_status(), setscheduler=_refuse)
    pr.end()                             # refused: counted, not raised, the state is unchanged
    assert pr.refused == 1 and pr.active and pr.switches == 0


def test_hardware_env_ends_real_time_with_the_trial_and_resumes_it_at_reset(tmp_path):
    calls = []
    env = HardwareEnv(SafeRobot(InProcessRobot(Emulator(StandInDynamics(), seed=0))),
                      log=TrialLog(tmp_path / "p.eedlog"))
    env.priority = R.TrialPriority(_fifo_status(), setscheduler=lambda tid, pol, par: calls.append(pol))
    env.reset(seed=0)
    env.step(np.zeros(4))
    assert calls == []                   # the trial runs at SCHED_FIFO
    env.end_trial("test")
    assert calls == [os.SCHED_OTHER]
    env.reset(seed=1)
    assert calls == [os.SCHED_OTHER, os.SCHED_FIFO]
    env.close()
    assert calls[-1] == os.SCHED_OTHER


def test_a_sched_fifo_thread_that_never_sleeps_is_paused_by_the_kernel_reserve_for_normal_tasks():
    """The mechanism TrialPriority avoids, on this kernel: RT throttling (sched_rt_runtime_us <
    sched_rt_period_us) or the fair server stops a FIFO thread that computes > 0.95 s while a normal
    task waits on its CPU. In a child process pinned to one CPU, with a normal busy task beside it."""
    import subprocess
    import sys
    import textwrap

    try:
        runtime = int(open("/proc/sys/kernel/sched_rt_runtime_us").read())
        period = int(open("/proc/sys/kernel/sched_rt_period_us").read())
    except (OSError, ValueError):
        pytest.skip("no RT bandwidth settings in /proc")
    if runtime < 0 or runtime >= period:
        pytest.skip("RT throttling is off on this kernel")
    code = textwrap.dedent("""
        import os, sys, time
        os.sched_setaffinity(0, {0})
        pid = os.fork()
        if pid == 0:                      # a normal task on the same CPU that always wants to run
            t = time.monotonic()
            while time.monotonic() - t < 4.0:
                pass
            os._exit(0)
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(20))
        except OSError:
            os.kill(pid, 9); print("refused"); sys.exit(0)
        t0 = last = time.perf_counter(); gap = 0.0
        while time.perf_counter() - t0 < 2.5:
            now = time.perf_counter(); gap = max(gap, now - last); last = now
        os.kill(pid, 9)
        print(gap)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr[-2000:]
    if out.stdout.strip() == "refused":
        pytest.skip("SCHED_FIFO not permitted here")
    gap = float(out.stdout.strip())
    reserve = (period - runtime) / 1e6
    assert gap >= 0.5 * reserve, f"largest pause {gap * 1e3:.1f} ms, reserve {reserve * 1e3:.0f} ms"


# --- hypervisor steal ----------------------------------------------------------------------------

def test_steal_is_parsed_per_cpu_and_nan_when_unavailable(tmp_path):
    stat = (b"cpu  10 0 5 100 0 0 0 9 0 0\ncpu0 5 0 2 50 0 0 0 7 0 0\ncpu1 5 0 3 50 0 0 0 2 0 0\n"
            b"intr 1 2 3\n")
    assert R.parse_steal(stat, {b"cpu0"}) == 7 and R.parse_steal(stat, {b"cpu0", b"cpu1"}) == 9
    path = tmp_path / "stat"
    path.write_bytes(stat)
    clock = R.StealClock(cpus=(1,), path=str(path))
    assert clock.available and clock.read() == pytest.approx(0.02)
    path.write_bytes(stat.replace(b"0 0 0 2 0 0\n", b"0 0 0 5 0 0\n"))
    assert clock.read() == pytest.approx(0.05)     # pread from offset 0 sees the new contents
    clock.close()
    assert math.isnan(clock.read())
    assert math.isnan(R.StealClock(cpus=(0,), path=str(tmp_path / "missing")).read())
    if os.path.exists("/proc/stat"):
        live = R.StealClock()
        assert live.read() >= 0.0
        live.close()


# --- the deadline miss (hardware.safety defines it) ------------------------------------------------

def test_a_miss_is_a_latency_beyond_one_period():
    d = SafetyParams().deadline
    assert d == pytest.approx(0.025)
    assert not is_deadline_miss(0.025) and is_deadline_miss(0.0251) and not is_deadline_miss(0.001)


class QueuedLink:
    """A Robot link that keeps its own arrival stamps on the safety layer's clock, and counts the
    frames it dropped as superseded (like UdpRobot)."""

    def __init__(self, clock, frames):
        self.clock = clock
        self.frames = list(frames)
        self.last_arrival = None
        self.frames_superseded = 0
        self.sent = 0

    def connect(self):
        pass

    def close(self):
        pass

    def read(self):
        frame, arrival, dropped = self.frames.pop(0)
        self.last_arrival = arrival
        self.frames_superseded += dropped
        return frame

    def start_trial(self, seed=None, terrain="flat", initial_speed=0.0):
        return self.read()

    def send(self, u):
        self.sent += 1

    def estop(self):
        pass


def test_latency_counts_from_the_frames_arrival_and_skipped_frames_are_misses():
    now = [1.0]
    clock = lambda: now[0]  # noqa: E731
    # frame 1 arrived 20 ms before it was read (the controller was busy), frame 2 on time,
    # frame 5 arrived after frames 3 and 4 had been dropped unanswered
    link = QueuedLink(clock, [(make_frame(seq=1), 0.980, 0), (make_frame(seq=2), 1.030, 0),
                              (make_frame(seq=5), 1.100, 2)])
    safe = SafeRobot(link, clock=clock)
    safe.read()
    now[0] += 0.010                      # 10 ms of compute: 30 ms after arrival
    safe.send(np.zeros(4))
    assert safe.last_latency == pytest.approx(0.030) and safe.deadline_misses == 1
    now[0] = 1.030
    safe.read()
    now[0] += 0.005
    safe.send(np.zeros(4))
    assert safe.last_latency == pytest.approx(0.005) and safe.deadline_misses == 1
    now[0] = 1.101
    safe.read()
    now[0] += 0.002
    safe.send(np.zeros(4))
    assert safe.deadline_misses == 3 and safe.frames_skipped == 2
    assert safe.report()["frames_skipped"] == 2


def test_a_link_on_another_clock_is_timed_from_the_read():
    now = [5.0]
    link = QueuedLink(time.monotonic, [(make_frame(seq=1), 0.0, 0)])   # stamps on another clock
    safe = SafeRobot(link, clock=lambda: now[0])
    safe.read()
    now[0] += 0.004
    safe.send(np.zeros(4))
    assert safe.last_latency == pytest.approx(0.004) and safe.deadline_misses == 0


def test_kernel_arrival_stamps_are_parsed_and_moved_to_the_monotonic_clock():
    from hardware.udp_robot import SO_TIMESTAMPNS
    if SO_TIMESTAMPNS is None:
        pytest.skip("no SO_TIMESTAMPNS on this platform")
    real = time.clock_gettime(time.CLOCK_REALTIME) - 0.050      # 50 ms ago, on the wall clock
    sec = int(real)
    anc = [(socket.SOL_SOCKET, SO_TIMESTAMPNS, struct.pack("@qq", sec, int((real - sec) * 1e9)))]
    t = kernel_arrival(anc)
    assert time.monotonic() - t == pytest.approx(0.050, abs=0.005)
    assert kernel_arrival(anc, clock=lambda: 0.0) is None           # only for the monotonic clock
    assert kernel_arrival([]) is None
    old = [(socket.SOL_SOCKET, SO_TIMESTAMPNS, struct.pack("@qq", sec - 3600, 0))]
    assert kernel_arrival(old) is None                               # a wall-clock step: refused


def test_a_frame_queued_in_the_socket_is_timed_from_its_arrival_over_udp():
    robot_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot_sock.bind(("127.0.0.1", 0))
    link = UdpRobot("127.0.0.1", robot_sock.getsockname()[1], timeout=1.0)
    try:
        link.connect()
        _, addr = robot_sock.recvfrom(4096)                          # the heartbeat: where to send
        safe = SafeRobot(link)
        robot_sock.sendto(P.encode_sensor_frame(make_frame(seq=1), session=77), addr)
        time.sleep(0.060)                                            # the controller is busy
        t_read = time.monotonic()
        safe.read()
        safe.send(np.zeros(4))
        deferred = False
        if link.kernel_stamps:  # stamped when the kernel took the datagram in: ~60 ms before the read
            waited = t_read - link.last_arrival
            if waited >= 0.030:
                assert safe.last_latency >= 0.030 and safe.deadline_misses == 1
            else:
                # the kernel processed the loopback datagram only at the read (seen once on this VM,
                # stamp 0.2 ms after t_read): its arrival is then the read, and the latency is small
                deferred = True
                assert safe.last_latency < 0.025 and safe.deadline_misses == 0
        else:  # no kernel stamps: timed from the read
            assert safe.last_latency < 0.025
        for seq in (2, 3, 4):                                        # three frames, one read
            robot_sock.sendto(P.encode_sensor_frame(make_frame(seq=seq), session=77), addr)
        time.sleep(0.05)
        assert safe.read().seq == 4 and safe.frames_skipped == 2
        assert link.report()["kernel_arrival_stamps"] == link.kernel_stamps
    finally:
        link.close()
        robot_sock.close()
    if deferred:
        pytest.skip("the kernel deferred the loopback receive to the read: the queued frame's "
                    "arrival-based timing was not exercised in this run")


# --- the command sent before the plan (HardwareEnv.send_now) ----------------------------------------

def test_send_now_sends_once_and_step_then_only_waits_for_the_next_frame(tmp_path):
    log = TrialLog(tmp_path / "early.eedlog")
    emulator = Emulator(StandInDynamics(), seed=0)
    env = HardwareEnv(SafeRobot(InProcessRobot(emulator)), log=log, trial_gc=R.TrialGC())
    env.reset(seed=0)
    assert not gc.isenabled()            # collection is off while the trial runs
    for k in range(10):
        u = np.full(4, 0.1 * k)
        if k % 2 == 0:
            sent = env.send_now(u)
            assert np.array_equal(sent, u)
        env.step(u)
    env.end_trial("test")
    assert gc.isenabled()
    env.close()
    # one per step (a resend after send_now would make it 15), + the holds of end_trial and close
    assert emulator.accepted["COMMAND"] == 10 + 2
    c = read_log(tmp_path / "early.eedlog")
    assert [r["sent_early"] for r in c.of_kind("command")] == [k % 2 == 0 for k in range(10)]
    timing = c.of_kind("timing")
    assert all(r["latency"] >= 0 and r["after"] >= 0 for r in timing)
    assert "steal" in timing[0] and timing[-1]["misses"] == 0


def test_summary_counts_late_steps_and_gaps_in_the_answered_frames(tmp_path):
    log = TrialLog(tmp_path / "s.eedlog")
    log.trial_start(1)
    log.sensor(make_frame(seq=10))
    for seq, latency in ((11, 0.004), (12, 0.030), (15, 0.003), (16, 0.010)):   # 13, 14 skipped
        log.timing(seq, compute=latency, latency=latency, steal=0.01 if seq == 12 else 0.0)
    log.trial_start(2)                   # a new trial: its first frame starts a new count
    log.sensor(make_frame(seq=40))
    log.timing(41, compute=0.002, latency=0.002, steal=0.0)
    log.close()
    out = summary(read_log(tmp_path / "s.eedlog"))
    assert out["steps"] == 5 and out["late_steps"] == 1 and out["frames_skipped"] == 2
    assert out["deadline_misses"] == 3 and out["late_steps_with_steal"] == 1
    assert out["latency_ms_max"] == pytest.approx(30.0) and out["steal_s_total"] == pytest.approx(0.01)
    assert out["late_steps_with_major_faults"] is None  # no fault counts in these records: not 0
    log = TrialLog(tmp_path / "f.eedlog")
    log.trial_start(1)
    log.sensor(make_frame(seq=10))
    for seq, latency, majflt in ((11, 0.030, 2), (12, 0.031, 0), (13, 0.003, 5)):
        log.timing(seq, compute=latency, latency=latency, majflt=majflt, minflt=0)
    log.close()
    out = summary(read_log(tmp_path / "f.eedlog"))
    assert out["late_steps_with_major_faults"] == 1 and out["major_faults_total"] == 7


def test_emulator_knows_when_a_controller_is_commanding():
    emu = Emulator(StandInDynamics(), seed=0)
    emu.receive(P.encode_heartbeat(session=5, seq=1, stamp=0.0), "c", 0.0)
    emu.sample(0.0)
    assert not emu.commanded                                         # no command yet: watchdog hold
    emu.receive(P.encode_command(np.zeros(4), session=5, seq=2, stamp=0.0, sensor_seq=1), "c", 0.002)
    assert emu.commanded
    emu.advance()
    emu.sample(0.2)                                                  # 200 ms later: the watchdog holds
    assert not emu.commanded


def test_robot_env_enters_real_time_at_the_first_trial_and_logs_it(tmp_path):
    """In a child process (the test process keeps its scheduling): the loop's thread gets SCHED_FIFO,
    or the nice fallback, or nothing; the log's ``realtime`` event and stderr say which."""
    import json
    import subprocess
    import sys
    import textwrap

    from tests.hardware.test_loopback import EmulatorProcess

    emu = EmulatorProcess(max_seconds=20)
    code = textwrap.dedent(f"""
        import gc, json, os, numpy as np
        from hardware.learning import robot_env
        env = robot_env("127.0.0.1:{emu.port}", log_path={str(tmp_path / "rt.eedlog")!r}, keyboard=False)
        env.reset(seed=0)
        inside = (os.sched_getscheduler(0), sorted(os.sched_getaffinity(0)), gc.isenabled())
        env.step(np.zeros(4)); env.end_trial("test")
        between = os.sched_getscheduler(0)
        env.reset(seed=1); second = os.sched_getscheduler(0)
        env.step(np.zeros(4)); env.end_trial("test"); env.close()
        watch = env.stallwatch.poll() if env.stallwatch is not None else "none"
        print(json.dumps({{"policy": inside[0], "cpus": inside[1], "gc_in_trial": inside[2],
                          "gc_after": gc.isenabled(), "watch": watch, "between": between,
                          "second": second, "after": os.sched_getscheduler(0)}}))
    """)
    try:
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                             env={**os.environ, "EED_HW_REALTIME": "1"})
    finally:
        emu.kill()
    assert out.returncode == 0, out.stderr[-2000:]
    child = json.loads(out.stdout.strip().splitlines()[-1])
    event = [r for r in read_log(tmp_path / "rt.eedlog").of_kind("event") if r["name"] == "realtime"]
    assert len(event) == 1 and event[0]["policy"] in ("SCHED_FIFO", "nice", "none")
    assert "real-time: " + event[0]["policy"] in out.stderr
    if event[0]["policy"] == "SCHED_FIFO":
        assert child["policy"] == os.SCHED_FIFO and event[0]["level"] == R.RealtimeParams().controller_priority
        # real-time during the trials only: the work between them (the refit) runs at the normal policy
        assert child["between"] == os.SCHED_OTHER and child["second"] == os.SCHED_FIFO
        assert child["after"] == os.SCHED_OTHER
        # the stall watch ran beside the loop and ended with it; its file sits beside the log
        assert child["watch"] not in ("none", None) and (tmp_path / "rt.eedlog.stalls.jsonl").exists()
        # memory is locked only when asked (EED_HW_MLOCK=1)
        assert event[0]["memory_locked"] is False
    timing = read_log(tmp_path / "rt.eedlog").of_kind("timing")
    assert timing and all(k in timing[0] for k in ("t_sent", "cpu", "runq", "latency", "majflt", "minflt"))
    # each trial's first step (two trials here) says where its start's time went, over UDP in detail
    first = [r for r in timing if "arrival_to_woken" in r]
    assert len(first) == 2 and all(r["resets_sent"] >= 1 and r["arrival_to_woken"] > -1e-3 and
                                   r["woken_to_started"] >= 0 and r["reset_to_arrival"] > 0 for r in first)
    if os.cpu_count() >= 2 and "affinity" not in event[0]["message"]:
        assert child["cpus"] == [0] == event[0]["cpus"]
    assert child["gc_in_trial"] is False and child["gc_after"] is True


def test_normal_policy_drops_real_time_around_its_body_and_restores_it():
    calls = []
    put = lambda tid, pol, par: calls.append((tid, pol, par.sched_priority))  # noqa: E731
    with R.normal_policy(lambda tid: os.SCHED_FIFO, lambda tid: os.sched_param(20), put):
        calls.append("body")
    assert calls == [(0, os.SCHED_OTHER, 0), "body", (0, os.SCHED_FIFO, 20)]
    calls.clear()
    with R.normal_policy(lambda tid: os.SCHED_OTHER, lambda tid: os.sched_param(0), put):
        calls.append("body")
    assert calls == ["body"]                  # not real-time: nothing to switch
    with pytest.raises(KeyError):             # the policy comes back even when the body fails
        with R.normal_policy(lambda tid: os.SCHED_FIFO, lambda tid: os.sched_param(7), put):
            raise KeyError("x")
    assert calls == ["body", (0, os.SCHED_OTHER, 0), (0, os.SCHED_FIFO, 7)]
    with R.normal_policy(lambda tid: os.SCHED_FIFO, lambda tid: os.sched_param(7), _refuse):
        calls.append("refused")               # refused: the body runs as it is
    assert calls[-1] == "refused"


def test_the_stall_watch_does_not_inherit_the_loops_real_time_priority(tmp_path):
    """A child forked from a SCHED_FIFO thread inherits its policy: the stall watch would run its
    0.3-0.45 s start-up at the loop's priority on the loop's CPU. spawn starts it at SCHED_OTHER."""
    import threading

    from hardware.stalls import spawn

    seen = {}

    def loop_thread():
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(20))
        except (AttributeError, OSError):
            seen["refused"] = True
            return
        child = spawn(tmp_path / "w.jsonl", None, None)  # no --priority: it keeps what it was given
        try:
            seen["child"] = os.sched_getscheduler(child.pid)
            seen["me"] = os.sched_getscheduler(0)
        finally:
            child.terminate()
            child.wait(timeout=10)
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))

    t = threading.Thread(target=loop_thread)
    t.start()
    t.join(timeout=30)
    if seen.get("refused"):
        pytest.skip("SCHED_FIFO not permitted here")
    assert seen == {"child": os.SCHED_OTHER, "me": os.SCHED_FIFO}
