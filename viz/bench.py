"""``eed bench view``: does the viewer slow the control loop? Step timing of a 40 Hz producer
(Sec. IV-A1's control rate) without and with the viewer attached, side by side in one run.

The producer is a stand-in until the learning loop exists: the toy walker of :mod:`viz.toy`
(``--walker toy``) or the MuJoCo replica standing (``--walker replica``), each step = physics +
building a :class:`viz.sources.ViewFrame` + ``QueueSource.push``. Variants, in this order:

* ``none``    -- nobody pulls (the queue just drops its oldest frames);
* ``viewer``  -- a :class:`viz.app.ViewerApp` pulls, no browser connected;
* ``browser`` -- the same with headless chromium connected and rendering (``--browser``; on this
  2-core machine the browser's software WebGL competes for the CPU, as a real viewer on the same
  machine would).

Each variant runs paced at 40 Hz (``paced``: compute time per step, and steps that missed their
25 ms slot) and then as fast as it can (``max``: steps per second). Printed as JSON with ratios
against ``none``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=3.0, help="seconds per variant and mode")
    parser.add_argument("--walker", choices=("toy", "replica"), default="toy")
    parser.add_argument("--browser", action="store_true",
                        help="also measure with headless chromium connected (needs /usr/bin/chromium)")
    parser.add_argument("--json", action="store_true", help="print only the JSON")


def make_walker(kind: str):
    if kind == "replica":
        from viz.replica import ReplicaWalker
        return ReplicaWalker(mode="stand")
    from viz.toy import ToyWalker
    return ToyWalker()


def time_producer(walker, sink, seconds: float, rate: float) -> dict:
    """Run a :class:`viz.toy.Producer` for ``seconds``; its per-step compute times in ms."""
    from viz.toy import Producer

    producer = Producer(walker, sink, rate=rate).start()
    time.sleep(seconds)
    producer.stop()
    if producer.error is not None:
        raise producer.error
    ms = np.array(producer.step_times) * 1e3
    return {"steps": int(len(ms)), "steps_per_s": round(len(ms) / seconds, 1),
            "step_ms_mean": round(float(ms.mean()), 3), "step_ms_p50": round(float(np.median(ms)), 3),
            "step_ms_p99": round(float(np.percentile(ms, 99)), 3), "step_ms_max": round(float(ms.max()), 3),
            "late_steps": int(producer.late) if rate > 0 else None}


def run_variant(name: str, walker, seconds: float) -> dict:
    from viz.app import ViewerApp
    from viz.headless import HeadlessBrowser, wait_for
    from viz.sources import QueueSource

    source = QueueSource(f"bench {name}")
    app = browser = None
    out: dict = {}
    try:
        if name != "none":
            app = ViewerApp(walker.model, source, port=0, verbose=False).start()
        if name == "browser":
            browser = HeadlessBrowser().__enter__()
            browser.open(app.url)
            out["client_connected"] = bool(wait_for(lambda: app.server.get_clients(), timeout=40))
        for mode, rate in (("paced", 1.0), ("max", 0.0)):
            updates0 = app.scene_updates if app else 0
            out[mode] = time_producer(walker, source.push, seconds, rate)
            if app is not None:
                out[mode]["scene_updates_per_s"] = round((app.scene_updates - updates0) / seconds, 1)
        if app is not None:
            out["viewer_errors"] = len(app.errors)
    finally:
        if browser is not None:
            browser.__exit__(None, None, None)
        if app is not None:
            app.stop()
    return out


def run(args: argparse.Namespace) -> int:
    variants = ["none", "viewer"]
    if args.browser:
        from viz.headless import chromium_available
        if not chromium_available():
            print("eed bench view: --browser needs /usr/bin/chromium (scripts/install-browser.sh)")
            return 2
        variants.append("browser")
    walker = make_walker(args.walker)
    results = {v: run_variant(v, walker, args.seconds) for v in variants}
    base = results["none"]
    ratios = {}
    for v in variants[1:]:
        ratios[v] = {
            "paced_step_ms_mean": round(results[v]["paced"]["step_ms_mean"] / base["paced"]["step_ms_mean"], 3),
            "paced_step_ms_p99": round(results[v]["paced"]["step_ms_p99"] / base["paced"]["step_ms_p99"], 3),
            "max_steps_per_s": round(results[v]["max"]["steps_per_s"] / base["max"]["steps_per_s"], 3),
        }
    report = {"benchmark": "view", "walker": args.walker, "control_hz": 40,
              "seconds_per_mode": args.seconds, "results": results, "ratio_vs_none": ratios}
    print(json.dumps(report, indent=None if args.json else 1))
    return 0
