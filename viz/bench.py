"""``eed bench view``: does the viewer slow the control loop? Step timing of a 40 Hz producer
(Sec. IV-A1's control rate) without and with the viewer attached, side by side in one run.

Producers: ``--walker learn`` is the learning loop itself (:class:`eed.learning.mbrl.Learner`, Fig. 4,
on the replica, ``--samples`` seconds of samples per variant, no evaluation trial): its step time is
the interval between successive steps of a trial (agent + pMPC + replica + the viewer's ``push``),
unpaced, as ``eed learn`` runs. ``--walker toy`` (:mod:`viz.toy`) and ``--walker replica`` (the
replica standing) are simple stand-ins, each step = physics + building a
:class:`viz.sources.ViewFrame` + ``QueueSource.push``. Variants, in this order:

* ``none``    -- nobody pulls (the queue just drops its oldest frames);
* ``viewer``  -- a :class:`viz.app.ViewerApp` pulls, no browser connected;
* ``browser`` -- the same with headless chromium connected and rendering (``--browser``; on this
  2-core machine the browser's software WebGL competes for the CPU, as a real viewer on the same
  machine would).

For the stand-ins each variant runs paced at 40 Hz (``paced``: compute time per step, and steps
that missed their 25 ms slot) and then as fast as it can (``max``: steps per second). Printed as
JSON with ratios against ``none``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import time

import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=3.0, help="seconds per variant and mode")
    parser.add_argument("--walker", choices=("learn", "toy", "replica"), default="learn",
                        help="the producer timed: the learning loop (default) or a stand-in")
    parser.add_argument("--samples", type=float, default=8.0,
                        help="--walker learn: seconds of samples per variant")
    parser.add_argument("--browser", action="store_true",
                        help="also measure with headless chromium connected (needs /usr/bin/chromium)")
    parser.add_argument("--repeats", type=int, default=3,
                        help="--walker learn: interleaved repetitions of the variants")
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


@contextlib.contextmanager
def browser_on(app, enabled: bool):
    """Headless chromium connected to ``app`` while the block runs (if ``enabled``); yields
    whether a client connected (None if not enabled)."""
    if not enabled:
        yield None
        return
    from viz.headless import HeadlessBrowser, wait_for

    with HeadlessBrowser() as browser:
        browser.open(app.url)
        yield bool(wait_for(lambda: app.server.get_clients(), timeout=40))


def ms_stats(seconds: list[float]) -> dict:
    ms = np.asarray(seconds) * 1e3
    return {"n": int(ms.size), "ms_mean": round(float(ms.mean()), 3),
            "ms_p50": round(float(np.median(ms)), 3), "ms_p99": round(float(np.percentile(ms, 99)), 3),
            "ms_max": round(float(ms.max()), 3)}


def time_learner(variant: str, samples_s: float, run_dir) -> dict:
    """Learn for ``samples_s`` seconds of samples with or without the live view; step intervals."""
    import time as _time

    from eed.learning.config import LearnConfig
    from eed.learning.mbrl import Learner
    from eed.learning.rundir import RunDir
    from viz.live import LiveView

    config = LearnConfig(samples_s=samples_s)
    stamps: list[tuple[float, int]] = []
    push_s: list[float] = []
    view = LiveView(None, port=0, verbose=False) if variant != "none" else None
    out: dict = {}
    with contextlib.ExitStack() as stack:
        if view is not None:
            stack.callback(view.stop)
            connected = stack.enter_context(browser_on(view.app, variant == "browser"))
            if connected is not None:
                out["client_connected"] = connected

        def on_step(record: dict) -> None:
            stamps.append((_time.perf_counter(), int(record["trial"])))
            if view is not None:
                t0 = _time.perf_counter()
                view.push(record)
                push_s.append(_time.perf_counter() - t0)

        learner = Learner(config, RunDir(run_dir), env=view.env if view else None, progress=False,
                          on_step=on_step)
        updates0 = view.app.scene_updates if view else 0
        cpu0 = view.app.cpu_s if view else 0.0
        t_start = _time.perf_counter()
        while learner.samples_s < config.samples_s:
            learner.run_one()
        wall = _time.perf_counter() - t_start
        t = np.array([s for s, _ in stamps])
        trial = np.array([k for _, k in stamps])
        same = trial[1:] == trial[:-1]
        out.update(steps=len(stamps), trials=len(learner.trials), wall_s=round(wall, 2),
                   step_interval=ms_stats(np.diff(t)[same]))
        if view is not None:
            out.update(push=ms_stats(push_s), dropped=view.source.dropped,
                       bad_records=view.bad_records, viewer_errors=len(view.app.errors),
                       scene_updates_per_s=round((view.app.scene_updates - updates0) / wall, 1),
                       viewer_cpu_fraction=round((view.app.cpu_s - cpu0) / wall, 3))
    return out


def run_learn(args: argparse.Namespace, variants: list[str]) -> dict:
    import tempfile

    runs: dict[str, list[dict]] = {v: [] for v in variants}
    with tempfile.TemporaryDirectory(prefix="eed-bench-view-") as tmp:
        for r in range(args.repeats):  # interleaved: none, viewer, ..., none, viewer, ...
            for v in variants:
                runs[v].append(time_learner(v, args.samples, f"{tmp}/{v}-{r}"))
    ratios = {}
    for v in variants[1:]:
        mean = [a["step_interval"]["ms_mean"] / b["step_interval"]["ms_mean"]
                for a, b in zip(runs[v], runs["none"])]
        p99 = [a["step_interval"]["ms_p99"] / b["step_interval"]["ms_p99"]
               for a, b in zip(runs[v], runs["none"])]
        ratios[v] = {"step_ms_mean_per_repeat": [round(x, 3) for x in mean],
                     "step_ms_p99_per_repeat": [round(x, 3) for x in p99],
                     "step_ms_mean_median": round(float(np.median(mean)), 3)}
    return {"benchmark": "view", "walker": "learn", "samples_s_per_variant": args.samples,
            "repeats": args.repeats, "results": runs, "ratio_vs_none": ratios}


def run_variant(name: str, walker, seconds: float) -> dict:
    from viz.app import ViewerApp
    from viz.sources import QueueSource

    source = QueueSource(f"bench {name}")
    app = ViewerApp(walker.model, source, port=0, verbose=False).start() if name != "none" else None
    out: dict = {}
    with contextlib.ExitStack() as stack:
        if app is not None:
            stack.callback(app.stop)
            connected = stack.enter_context(browser_on(app, name == "browser"))
            if connected is not None:
                out["client_connected"] = connected
        for mode, rate in (("paced", 1.0), ("max", 0.0)):
            updates0 = app.scene_updates if app else 0
            out[mode] = time_producer(walker, source.push, seconds, rate)
            if app is not None:
                out[mode]["scene_updates_per_s"] = round((app.scene_updates - updates0) / seconds, 1)
        if app is not None:
            out["viewer_errors"] = len(app.errors)
    return out


def run(args: argparse.Namespace) -> int:
    variants = ["none", "viewer"]
    if args.browser:
        from viz.headless import chromium_available
        if not chromium_available():
            print("eed bench view: --browser needs /usr/bin/chromium (scripts/install-browser.sh)")
            return 2
        variants.append("browser")
    if args.walker == "learn":
        print(json.dumps(run_learn(args, variants), indent=None if args.json else 1))
        return 0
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
