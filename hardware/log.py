"""Trial logs written as the trial runs: append-only, length-prefixed, CRC-checked JSON records.

A log file is::

    b"EEDLOG\\x01\\n"                          (8 bytes: magic, format version 1, newline)
    record*                                  record = length u32 LE | crc32 u32 LE | payload
    payload = UTF-8 JSON object with a "kind" key (length bytes; crc32 = zlib.crc32(payload))

Why this format: JSON keeps every record self-describing and readable by the viser replay, the
tutorials and any other language without this package (msgpack is not installed, and a schema in
struct+numpy bytes would have to be versioned by hand for every new planner output); the binary
length + CRC framing is what makes a torn tail detectable, which plain JSON lines cannot promise.
Each record is encoded when it is appended and handed to the OS by a writer thread within
milliseconds (a SIGKILL loses only the records still queued: ~2 ms of them measured), which also
calls ``os.fsync`` every ``fsync_interval`` = 1 s, so a power cut loses at most ~1 s. Neither runs in
the caller's 40 Hz loop: fsync takes ~12 ms, up to 100 ms, here, and a plain ``write(2)`` of a 4 kB
step now and then stalls for 10-50 ms on this VM's disk (measured: 2-4 of ~770 writes in
20 s, while a loop without writes beside it never passed 2 ms).

Readers stop at the first incomplete or corrupt record and say so (``LogContents.truncated``).
Arrays are stored as ``{"$nd": dtype, "shape": [...], "data": [...]}`` and come back as numpy
arrays; non-finite floats as ``{"$f": "inf"}`` (JSON has no inf/nan). Record kinds and fields are documented in ``hardware/LOG_FORMAT.md``.
"""

from __future__ import annotations

import collections
import json
import math
import os
import struct
import threading
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from eed.observation import SensorFrame
from eed.params import RobotParams
from hardware.interface import HardwareFrame

MAGIC = b"EEDLOG\x01\n"
FRAMING = struct.Struct("<II")
MAX_RECORD = 64 * 1024 * 1024
"""Largest record a reader accepts, bytes (a larger length field means corruption)."""


def _to_json(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind not in "biuf":
            raise TypeError(f"only numeric arrays can be logged, got dtype {obj.dtype}")
        return {"$nd": obj.dtype.str.lstrip("<>|="), "shape": list(obj.shape),
                "data": [_float(x) for x in obj.ravel().tolist()]}
    if isinstance(obj, (np.floating, float)):
        return _float(float(obj))
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, dict):
        return {str(k): _to_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_to_json(v) for v in obj]
    return obj


def _float(x):
    """JSON has no inf/nan: store them as {"$f": "inf"|"-inf"|"nan"}, read back as floats."""
    if isinstance(x, float) and not math.isfinite(x):
        return {"$f": repr(x)}
    return x


def _from_json(obj: Any) -> Any:
    if isinstance(obj, dict):
        if "$nd" in obj:
            data = [_from_json(v) for v in obj["data"]]
            return np.array(data, dtype=obj["$nd"]).reshape(obj["shape"])
        if set(obj) == {"$f"}:
            return float(obj["$f"])
        return {k: _from_json(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_from_json(v) for v in obj]
    return obj


def frame_record(frame: HardwareFrame) -> dict:
    """The fields of a ``sensor`` record (kind added by :meth:`TrialLog.sensor`)."""
    s = frame.sensor
    return {"seq": frame.seq, "stamp": frame.stamp, "t": s.t, "theta_act": s.theta_act,
            "theta_spr": s.theta_spr, "theta_act_dot": s.theta_act_dot, "theta_spr_dot": s.theta_spr_dot,
            "theta_T": s.theta_T, "theta_T_dot": s.theta_T_dot, "F_foot": s.F_foot,
            "imu_yaw": frame.imu_yaw, "boom_angle": frame.boom_angle, "u_applied": frame.u_applied,
            "status": frame.status, "trial": frame.trial, "cmd_seq": frame.cmd_seq,
            "cmd_age": frame.cmd_age}


def frame_from_record(rec: dict) -> HardwareFrame:
    """Inverse of :func:`frame_record` (extras are not logged)."""
    sensor = SensorFrame(t=rec["t"], theta_act=rec["theta_act"], theta_spr=rec["theta_spr"],
                         theta_act_dot=rec["theta_act_dot"], theta_spr_dot=rec["theta_spr_dot"],
                         theta_T=rec["theta_T"], theta_T_dot=rec["theta_T_dot"], F_foot=rec["F_foot"])
    return HardwareFrame(seq=rec["seq"], stamp=rec["stamp"], sensor=sensor, imu_yaw=rec["imu_yaw"],
                         boom_angle=rec["boom_angle"], u_applied=rec["u_applied"], status=rec["status"],
                         trial=rec["trial"], cmd_seq=rec["cmd_seq"], cmd_age=rec["cmd_age"])


def encode_record(record: dict) -> bytes:
    """One framed record: length | crc32 | JSON payload."""
    if "kind" not in record:
        raise ValueError("a log record needs a 'kind'")
    payload = json.dumps(_to_json(record), separators=(",", ":"), allow_nan=False).encode("utf-8")
    return FRAMING.pack(len(payload), zlib.crc32(payload)) + payload


class TrialLog:
    """Append-only writer. Use as a context manager; every append is encoded at once and reaches
    the OS within milliseconds, from a writer thread (which also fsyncs every ``fsync_interval``)."""

    def __init__(self, path: str | os.PathLike, meta: dict | None = None, fsync_interval: float = 1.0) -> None:
        self.path = Path(path)
        if not fsync_interval > 0:
            raise ValueError(f"fsync_interval must be positive, got {fsync_interval!r}")
        self.fsync_interval = fsync_interval
        new = not self.path.exists() or self.path.stat().st_size == 0
        if not new:
            contents = read_log(self.path)  # appending to an existing log: cut a torn tail first
            if contents.truncated:
                with open(self.path, "r+b") as f:
                    f.truncate(contents.valid_bytes)
        self._f = open(self.path, "ab", buffering=0)
        if new:
            self._f.write(MAGIC)
        self.records = 0
        self._written = 0
        self._synced = 0
        self._error: BaseException | None = None
        self._pending: collections.deque[bytes] = collections.deque()
        self._deferred: collections.deque[dict] = collections.deque()
        self._wake = threading.Event()
        self._stop = threading.Event()
        # write(2) itself stalls for 10-50 ms now and then on this VM's disk (and fsync takes ~12 ms,
        # up to 100 ms): both run in this thread, never in the caller's 40 Hz loop
        self._writer = threading.Thread(target=self._write_loop, name="trial-log-writer", daemon=True)
        self._writer.start()
        if meta is not None:
            self.append({"kind": "meta", **meta})

    def _drain(self) -> None:
        chunks = []
        while self._pending:
            chunks.append(self._pending.popleft())
        if chunks:
            self._f.write(b"".join(chunks))   # unbuffered: the records reach the OS now
            self._written += len(chunks)

    def _write_loop(self) -> None:
        next_sync = time.monotonic() + self.fsync_interval
        try:
            while True:
                self._wake.wait(timeout=max(0.0, next_sync - time.monotonic()))
                self._wake.clear()
                self._drain()
                if time.monotonic() >= next_sync:
                    if self._written != self._synced:
                        n = self._written
                        os.fsync(self._f.fileno())
                        self._synced = n
                    next_sync = time.monotonic() + self.fsync_interval
                if self._stop.is_set():
                    self._drain()
                    return
        except BaseException as exc:  # noqa: BLE001  (disk full, closed file): reported by append/close
            self._error = exc

    def append(self, record: dict, defer: bool = False) -> None:
        """Encode the record now (a snapshot of its values) and queue it for the writer thread,
        which hands it to the OS within milliseconds.

        ``defer=True``: keep the record (its top-level arrays copied) and encode it at the next
        :meth:`encode_deferred`, :meth:`append` or :meth:`close`, in order. A 40 Hz loop defers the
        records of the frame it has just read and encodes them once its command has left: the JSON
        encoding (about a millisecond per step) is then not between a frame's arrival and its
        command. Nested containers of a deferred record must not change before it is encoded."""
        if self._error is not None:
            raise OSError(f"trial log {self.path}: the writer failed: {self._error!r}") from self._error
        if defer:
            self._deferred.append({k: v.copy() if isinstance(v, np.ndarray) else v for k, v in record.items()})
            return
        self.encode_deferred()
        self._pending.append(encode_record(record))
        self.records += 1
        self._wake.set()

    def encode_deferred(self) -> None:
        """Encode the deferred records (:meth:`append` with ``defer=True``) and queue them for the
        writer thread."""
        if not self._deferred:
            return
        while self._deferred:
            self._pending.append(encode_record(self._deferred.popleft()))
            self.records += 1
        self._wake.set()

    # convenience writers for the record kinds of LOG_FORMAT.md
    def trial_start(self, trial: int, **info) -> None:
        self.append({"kind": "trial_start", "trial": trial, "wall": time.time(), **info})

    def sensor(self, frame: HardwareFrame, defer: bool = False) -> None:
        self.append({"kind": "sensor", **frame_record(frame)}, defer)

    def command(self, seq: int, u_requested, u_sent, defer: bool = False, **info) -> None:
        self.append({"kind": "command", "seq": seq, "u_requested": np.asarray(u_requested, dtype=float),
                     "u_sent": np.asarray(u_sent, dtype=float), **info}, defer)

    def planner(self, seq: int, defer: bool = False, **outputs) -> None:
        self.append({"kind": "planner", "seq": seq, **outputs}, defer)

    def timing(self, seq: int, defer: bool = False, **durations_s) -> None:
        self.append({"kind": "timing", "seq": seq, **durations_s}, defer)

    def event(self, name: str, **info) -> None:
        self.append({"kind": "event", "name": name, **info})

    def trial_end(self, trial: int, reason: str, **info) -> None:
        self.append({"kind": "trial_end", "trial": trial, "reason": reason, **info})

    def close(self) -> None:
        try:
            self.encode_deferred()
        finally:
            self._close()

    def _close(self) -> None:
        self._stop.set()
        self._wake.set()
        self._writer.join(timeout=5.0)
        if not self._f.closed:
            try:
                if not self._writer.is_alive():
                    self._drain()             # whatever the writer had not written (or if it failed)
                os.fsync(self._f.fileno())
            except OSError as exc:
                self._error = self._error or exc
            finally:
                self._f.close()
        if self._error is not None:
            raise OSError(f"trial log {self.path}: the writer failed: {self._error!r}") from self._error

    def __enter__(self) -> "TrialLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class LogContents:
    records: list[dict] = field(default_factory=list)
    truncated: bool = False
    """True when the file ends in an incomplete or corrupt record (everything before it is read)."""
    valid_bytes: int = 0
    """Length of the file prefix made of complete, CRC-valid records."""
    problem: str | None = None

    def of_kind(self, kind: str) -> list[dict]:
        return [r for r in self.records if r.get("kind") == kind]

    def frames(self) -> list[HardwareFrame]:
        return [frame_from_record(r) for r in self.of_kind("sensor")]


def command_arrival(sensor_records: list[dict], period: float = RobotParams().dt) -> np.ndarray:
    """Seconds from each frame's sampling to the arrival at the robot of the command that answered it
    (robot clock): the next frame of the trial reports its last command's age ``cmd_age``, so that
    command arrived at ``stamp_{k+1} - cmd_age_{k+1}``; it answered frame k when it arrived after
    frame k was sampled and within one period after frame k+1 was. The servo's own delay after
    arrival is the robot's (the emulator's ``--latency``) and adds to it."""
    out = []
    for a, b in zip(sensor_records, sensor_records[1:]):
        if a.get("trial") != b.get("trial") or not np.isfinite(b.get("cmd_age", np.inf)):
            continue
        arrived = b["stamp"] - b["cmd_age"]
        if a["stamp"] <= arrived <= b["stamp"] + period:
            out.append(arrived - a["stamp"])
    return np.array(out)


LATENCY_REGIMES = ((5.0, "u* alone walks (up to ~5 ms)"),
                   (15.0, "u* needs a prediction of the state when its command acts (10-15 ms)"),
                   (20.0, "beyond a constant-rate predictor: the phase switches must be anticipated "
                          "(~20 ms: a fixed DS duration or a learned switch, L24 / L25)"),
                   (math.inf, "beyond every hand rule measured: u* needs a learned model of the state when "
                              "its command acts (L26) and a learned lift-off, read early (L31; 25 ms, one "
                              "period, and more)"))
"""(upper bound in ms, condition) of a command latency on the replica (papers/kuo2023_eed/results.md#latency)."""


def latency_regime(latency_ms: float) -> str:
    return next(text for bound, text in LATENCY_REGIMES if latency_ms <= bound + 1e-9)


def summary(contents: LogContents, deadline: float = RobotParams().dt, stalls=None) -> dict:
    """Numbers of a controller-side log (written by :class:`hardware.learning.HardwareEnv`):
    steps, trials and how they ended; control-step compute time (frame read -> command sent) and
    latency (frame arrival -> command sent) median / p99 / max in ms; deadline misses as
    :mod:`hardware.safety` defines them: steps with latency > ``deadline`` plus frames never
    answered (a gap in the frame sequence numbers answered within a trial, ``frames_skipped``).
    Logs written before latencies were recorded count compute > ``deadline`` instead. With
    ``stalls`` (the (K, 2) gaps of :func:`hardware.stalls.read_stalls`), also how many of the misses
    a machine stall explains (:func:`hardware.stalls.attribute`)."""
    compute, latency, steal, majflt, skipped = [], [], [], [], 0
    late_plans, late_plan_ms = [], []  # per planner record, where the loop planned on a helper thread
    placed = []  # steps with t_sent, for the stall attribution
    last_seq = None
    for r in contents.records:
        kind = r.get("kind")
        if kind == "trial_start":
            last_seq = None
        elif kind == "sensor" and last_seq is None:
            last_seq = r.get("seq")             # the trial's first frame
        elif kind == "planner" and "plan_late" in r:
            late_plans.append(bool(r["plan_late"]))
            if r["plan_late"]:
                late_plan_ms.append((r.get("late_plan_wait_ms", np.nan), r.get("late_plan_ms", np.nan)))
        elif kind == "timing":
            if "compute" in r:
                compute.append(r["compute"])
            if "latency" in r and np.isfinite(r["latency"]):
                latency.append(r["latency"])
                steal.append(r.get("steal", np.nan))
                majflt.append(r.get("majflt", np.nan))
            gap = max(0, int(r["seq"]) - int(last_seq) - 1) if last_seq is not None and "seq" in r else 0
            skipped += gap
            if "t_sent" in r and "latency" in r:
                placed.append({"t_sent": r["t_sent"], "latency": r["latency"], "skipped": gap,
                               "wait": r.get("wait", 0.0)})
            last_seq = r.get("seq")
    compute_ms, latency_ms = np.array(compute) * 1e3, np.array(latency) * 1e3
    ends: dict[str, int] = {}
    for r in contents.of_kind("trial_end"):
        ends[r["reason"]] = ends.get(r["reason"], 0) + 1
    out = {"steps": int(compute_ms.size), "trials": len(contents.of_kind("trial_start")),
           "trial_ends": ends, "events": {}, "truncated": contents.truncated}
    for r in contents.of_kind("event"):
        out["events"][r["name"]] = out["events"].get(r["name"], 0) + 1
    if late_plans:  # the background plan was not done when its step's frame was read: u* then
        out.update(plans_late=int(sum(late_plans)))
        waits, runs = (np.array([t[k] for t in late_plan_ms], dtype=float) for k in (0, 1))
        if np.isfinite(runs).any():  # how long the late plans waited to start and ran, ms
            out.update(late_plan_wait_ms_median=float(np.nanmedian(waits)),
                       late_plan_ms_median=float(np.nanmedian(runs)), late_plan_ms_max=float(np.nanmax(runs)))
    arrival_ms = 1e3 * command_arrival(contents.of_kind("sensor"))
    if arrival_ms.size:  # frame sampled -> its command at the robot, the servo's own delay not included
        out.update(command_arrival_ms_median=float(np.median(arrival_ms)),
                   command_arrival_ms_p99=float(np.percentile(arrival_ms, 99)),
                   command_latency_regime=latency_regime(float(np.median(arrival_ms))))
    if compute_ms.size:
        out.update(compute_ms_median=float(np.median(compute_ms)),
                   compute_ms_p99=float(np.percentile(compute_ms, 99)), compute_ms_max=float(compute_ms.max()))
    if latency_ms.size:
        late = int(np.sum(latency_ms > 1e3 * deadline))
        out.update(latency_ms_median=float(np.median(latency_ms)),
                   latency_ms_p99=float(np.percentile(latency_ms, 99)), latency_ms_max=float(latency_ms.max()),
                   late_steps=late, frames_skipped=skipped, deadline_misses=late + skipped,
                   late_steps_with_steal=int(np.sum((latency_ms > 1e3 * deadline) & (np.array(steal) > 0))),
                   steal_s_total=float(np.nansum(steal)),
                   # None for logs written before the fault counts were recorded
                   late_steps_with_major_faults=(int(np.sum((latency_ms > 1e3 * deadline) & (np.array(majflt) > 0)))
                                                 if np.isfinite(majflt).any() else None),
                   major_faults_total=int(np.nansum(majflt)) if np.isfinite(majflt).any() else None,
                   deadline_definition="latency (frame arrival -> command sent) > 1/f, or a frame never "
                                       "answered (hardware.safety)")
        if stalls is not None and placed:
            from hardware.stalls import attribute

            out["stall_attribution"] = {**attribute(placed, stalls, deadline), "stalls": int(len(stalls)),
                                        "stalled_s": float(np.sum(stalls[:, 1] - stalls[:, 0])) if len(stalls) else 0.0}
    elif compute_ms.size:
        out.update(deadline_misses=int(np.sum(compute_ms > 1e3 * deadline)),
                   deadline_definition="compute (frame read -> command sent) > 1/f (log without latencies)")
    return out


def iter_records(data: bytes) -> Iterator[tuple[int, dict]]:
    """Yield (end offset, record) for each complete valid record of a log's bytes; stops at the
    first bad one (raising nothing)."""
    off = len(MAGIC)
    while off + FRAMING.size <= len(data):
        n, crc = FRAMING.unpack_from(data, off)
        start, end = off + FRAMING.size, off + FRAMING.size + n
        if n > MAX_RECORD or end > len(data):
            return
        payload = data[start:end]
        if zlib.crc32(payload) != crc:
            return
        try:
            rec = _from_json(json.loads(payload.decode("utf-8")))
        except (UnicodeDecodeError, json.JSONDecodeError):
            return
        if not isinstance(rec, dict):
            return
        yield end, rec
        off = end


def read_log(path: str | os.PathLike) -> LogContents:
    """Read every complete record of a (possibly truncated or still growing) log file."""
    return read_log_bytes(Path(path).read_bytes(), name=str(path))


def read_log_bytes(data: bytes, name: str = "<bytes>") -> LogContents:
    """:func:`read_log` on the bytes of a log."""
    if not data.startswith(MAGIC):
        if MAGIC.startswith(data):  # killed before even the magic was complete
            return LogContents(truncated=bool(data), valid_bytes=0, problem="no header yet" if data else None)
        raise ValueError(f"{name} is not an eed trial log (magic {data[:8]!r})")
    out = LogContents(valid_bytes=len(MAGIC))
    for end, rec in iter_records(data):
        out.records.append(rec)
        out.valid_bytes = end
    if out.valid_bytes != len(data):
        out.truncated = True
        out.problem = f"{len(data) - out.valid_bytes} trailing bytes are not a complete valid record"
    return out
