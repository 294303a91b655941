"""``eed bench view``: does the viewer slow the control loop? Step timing of a 40 Hz producer
(Sec. IV-A1's control rate) without and with the viewer attached, side by side in one run.

Producers: ``--walker learn`` is the learning loop itself (:class:`eed.learning.mbrl.Learner`, Fig. 4,
on the replica, ``--samples`` seconds of samples per variant, no evaluation trial): its step time is
the interval between successive steps of a trial (agent + pMPC + replica + the viewer's ``push``),
unpaced, as ``eed learn`` runs. ``--walker toy`` (:mod:`viz.toy`), ``--walker replica`` (the
replica standing) and ``--walker replica-scripted`` (the replica under the No-pMPC controls of
:mod:`viz.replica`: it walks, falls, restarts) are simple stand-ins, each step = physics + building a
:class:`viz.sources.ViewFrame` + ``QueueSource.push``. Variants, in this order:

* ``none``    -- nobody pulls (the queue just drops its oldest frames);
* ``viewer``  -- the live view ``eed learn --view`` starts (``--walker learn``: in its own process,
  :mod:`viz.process`; the stand-ins: a :class:`viz.app.ViewerApp` in-process), no browser connected;
* ``viewer_thread`` -- (``--walker learn``) the same viewer as threads of the learner's process
  (:class:`viz.live.LiveView`), to compare;
* ``browser`` -- ``viewer`` with headless chromium connected and rendering (``--browser``; on this
  2-core machine the browser's software WebGL competes for the CPU, as a real viewer on the same
  machine would);
* ``browser_nice`` -- the same with every chromium thread at nice 19 (``--browser``): the browser only
  gets the CPU the control loop leaves, as a viewer on a separate machine (or a niced one) would;
* ``browser_noaa`` -- ``browser`` with WebGL multisampling off in chromium
  (:data:`viz.headless.NO_MSAA_FLAGS`): what the antialiasing costs the software renderer per frame;
* ``browser_thread`` -- (``--walker learn --browser``) ``viewer_thread`` with the browser.

With a browser, the *client side* is measured in the page (:func:`viz.headless.client_meter`):
pose-update batches the page received per second, WebGL frames it rendered per second and *distinct*
frames (renders showing a pose that arrived since the previous render) per second -- over the whole
run (``client_all``) and over the spans where the walker moved (``client_moving``: steps less than
0.1 s apart; between trials the learner fits its model and nothing moves). ``viewer_tick`` gives
the viewer thread's wall and CPU time per tick: wall well above CPU means it waited (for the GIL or
for a core).

For the stand-ins each variant runs paced at 40 Hz (``paced``: compute time per step, and steps
that missed their 25 ms slot) and then as fast as it can (``max``: steps per second); with a
browser, each mode also has the page's rates (``client``) over all of it: the walker moves (nearly)
all the time, which makes the stand-ins the steadier frame-rate measurement. Printed as
JSON with ratios against ``none``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import threading
import time

import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=3.0, help="seconds per variant and mode")
    parser.add_argument("--walker", choices=("learn", "toy", "replica", "replica-scripted"),
                        default="learn",
                        help="the producer timed: the learning loop (default) or a stand-in (the "
                             "toy, the replica standing, or walking under the No-pMPC controls)")
    parser.add_argument("--samples", type=float, default=8.0,
                        help="--walker learn: seconds of samples per variant")
    parser.add_argument("--learn-options", default="{}", metavar="JSON",
                        help="--walker learn: LearnConfig fields of the timed run as a JSON object, e.g. "
                             "'{\"ds_lookahead\": 16, \"plan_phases\": \"ds\"}' (default: the paper's)")
    parser.add_argument("--browser", action="store_true",
                        help="also measure with headless chromium connected (needs /usr/bin/chromium)")
    parser.add_argument("--repeats", type=int, default=3,
                        help="--walker learn: interleaved repetitions of the variants")
    parser.add_argument("--variants", default=None,
                        help="comma-separated subset of the variants to run, in the order given "
                             "(e.g. none,browser; ratios need none); default: all that apply")
    parser.add_argument("--viewport", default="1280x720",
                        help="--browser: the headless page's size WIDTHxHEIGHT in CSS pixels "
                             "(the 3D canvas is what the docked panels leave of it)")
    parser.add_argument("--pixel-ratio", type=float, default=None,
                        help="--browser: draw the 3D canvas at this many device pixels per CSS "
                             "pixel (viser's fixedDpr); default: viser's adaptive ratio")
    parser.add_argument("--json", action="store_true", help="print only the JSON")


def make_walker(kind: str):
    if kind in ("replica", "replica-scripted"):
        from viz.replica import ReplicaWalker
        return ReplicaWalker(mode="stand" if kind == "replica" else "scripted")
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


BROWSER = {"viewport": "1280x720", "pixel_ratio": None}
"""The headless page's size and 3D pixel ratio for the browser variants (``--viewport``,
``--pixel-ratio``)."""


@contextlib.contextmanager
def browser_on(url: str, clients, enabled: bool, niceness: int = 0, extra_args: tuple[str, ...] = ()):
    """Headless chromium on ``url`` while the block runs (if ``enabled``), with the client meter
    installed, at :data:`BROWSER`'s viewport and pixel ratio; ``clients()`` counts the viewer's
    connected clients. Yields ``(connected, browser, page)`` (``(None, None, None)`` if not
    enabled)."""
    if not enabled:
        yield None, None, None
        return
    from viz.headless import (HeadlessBrowser, install_client_meter, parse_viewport, wait_for,
                              with_pixel_ratio)

    with HeadlessBrowser(viewport=parse_viewport(BROWSER["viewport"]), extra_args=extra_args) as browser:
        install_client_meter(browser.context)
        page = browser.open(with_pixel_ratio(url, BROWSER["pixel_ratio"]))
        connected = bool(wait_for(lambda: clients() > 0, timeout=40))
        stop = threading.Event()
        if niceness:
            # chromium (as root) gives threads it starts later their own priorities (seen: -8, 0, 5):
            # keep lowering them while the block runs
            def keep_niced() -> None:
                while not stop.wait(0.5):
                    browser.renice(niceness)
            browser.renice(niceness)
            threading.Thread(target=keep_niced, name="renice-browser", daemon=True).start()
        time.sleep(1.0)  # the first frames (scene build, shader compile) are not the steady state
        try:
            yield connected, browser, page
        finally:
            stop.set()


def ms_stats(seconds: list[float]) -> dict:
    ms = np.asarray(seconds) * 1e3
    return {"n": int(ms.size), "ms_mean": round(float(ms.mean()), 3),
            "ms_p50": round(float(np.median(ms)), 3), "ms_p99": round(float(np.percentile(ms, 99)), 3),
            "ms_max": round(float(ms.max()), 3)}


LEARN_VARIANTS = {
    # variant: (viewer, in its own process, browser, browser niceness)
    "none": (False, False, False, 0),
    "viewer": (True, True, False, 0),
    "viewer_thread": (True, False, False, 0),
    "browser": (True, True, True, 0),
    "browser_thread": (True, False, True, 0),
    "browser_nice": (True, True, True, 19),
    "browser_noaa": (True, True, True, 0),
}


def browser_args(variant: str) -> tuple[str, ...]:
    """Extra chromium flags of a browser variant: ``browser_noaa`` turns WebGL MSAA off."""
    from viz.headless import NO_MSAA_FLAGS

    return NO_MSAA_FLAGS if variant == "browser_noaa" else ()


def viewer_numbers(stats: dict, t_start: float, wall: float, moving) -> dict:
    """Scene-update rates and viewer-tick costs from :meth:`viz.app.ViewerApp.stats` time stamps."""
    ups = np.array([u for u in stats["update_times"] if u >= t_start])
    ticks = np.array([row for row in stats["tick_log"] if row[0] >= t_start]).reshape(-1, 3)
    span = sum(b - a for a, b in moving)
    n_moving = sum(int(np.count_nonzero((ups >= a) & (ups < b))) for a, b in moving)
    return {"scene_updates_per_s": round(len(ups) / wall, 1),
            "scene_updates_per_s_moving": round(n_moving / span, 1) if span > 0 else None,
            "viewer_tick": {"ticks_per_s": round(len(ticks) / wall, 1),
                            "wall_ms_mean": round(1e3 * float(ticks[:, 1].mean()), 3) if len(ticks) else None,
                            "cpu_ms_mean": round(1e3 * float(ticks[:, 2].mean()), 3) if len(ticks) else None},
            "viewer_errors": len(stats["errors"])}


def time_learner(variant: str, samples_s: float, run_dir, options: dict | None = None) -> dict:
    """Learn for ``samples_s`` seconds of samples with or without the live view; step intervals."""
    from eed.learning.config import LearnConfig
    from eed.learning.mbrl import Learner
    from eed.learning.rundir import RunDir
    from eed.options import controls
    from viz.headless import canvas_size, client_meter, flow_windows, page_clock
    from viz.live import start_live_view

    with_view, own_process, with_browser, niceness = LEARN_VARIANTS[variant]
    config = LearnConfig(**{**(options or {}), "samples_s": samples_s})
    stamps: list[tuple[float, int]] = []
    push_s: list[float] = []
    view = (start_live_view(port=0, verbose=False, process=own_process) if with_view else None)
    out: dict = {"viewer_process": own_process if with_view else None}
    with contextlib.ExitStack() as stack:
        page = browser = None
        if view is not None:
            stack.callback(view.stop)
            connected, browser, page = stack.enter_context(browser_on(
                view.url, view.client_count, with_browser, niceness, browser_args(variant)))
            if connected is not None:
                out["client_connected"] = connected
        if page is not None:
            page_t0, perf_t0, cpu_b0 = page_clock(page), time.perf_counter(), browser.cpu_seconds()

        def on_step(record: dict) -> None:
            stamps.append((time.perf_counter(), int(record["trial"])))
            if view is not None:
                t0 = time.perf_counter()
                view.push(record)
                push_s.append(time.perf_counter() - t0)

        learner = Learner(config, RunDir(run_dir), env=view.env if view else None, progress=False,
                          on_step=on_step, controls=controls(config))
        t_start = time.perf_counter()
        while learner.samples_s < config.samples_s:
            learner.run_one()
        wall = time.perf_counter() - t_start
        t = np.array([s for s, _ in stamps])
        trial = np.array([k for _, k in stamps])
        same = trial[1:] == trial[:-1]
        moving = flow_windows(t)
        out.update(steps=len(stamps), trials=len(learner.trials), wall_s=round(wall, 2),
                   moving_s=round(sum(b - a for a, b in moving), 2),
                   step_interval=ms_stats(np.diff(t)[same]))
        if page is not None:
            def on_page(a: float) -> float:
                return page_t0 + (a - perf_t0) * 1e3
            out["client_all"] = client_meter(page, page_t0)
            out["client_moving"] = client_meter(page, page_t0,
                                                [(on_page(a), on_page(b)) for a, b in moving])
            out["browser_cpu_fraction"] = round((browser.cpu_seconds() - cpu_b0) / wall, 3)
            out["canvas"] = canvas_size(page)
    if view is not None:  # stopped by now: a viewer process has sent its final counters
        stats = view.stats()
        if stats is not None:
            out.update(viewer_numbers(stats, t_start, wall, moving))
        out.update(push=ms_stats(push_s), dropped=view.dropped if own_process else view.source.dropped,
                   bad_records=view.bad_records)
    return out


def learn_options(args: argparse.Namespace) -> dict:
    """``--learn-options`` as a dict of LearnConfig fields (ValueError if it is not one)."""
    import dataclasses

    from eed.learning.config import LearnConfig

    try:
        options = json.loads(getattr(args, "learn_options", "{}") or "{}")
    except json.JSONDecodeError as err:
        raise ValueError(f"--learn-options is not JSON: {err}") from None
    known = {f.name for f in dataclasses.fields(LearnConfig)}
    if not isinstance(options, dict) or set(options) - known:
        raise ValueError(f"--learn-options must be a JSON object of LearnConfig fields ({', '.join(sorted(known))})")
    LearnConfig(**options)  # validates the values
    return options


def run_learn(args: argparse.Namespace, variants: list[str]) -> dict:
    import os
    import tempfile

    load_before = os.getloadavg()
    runs: dict[str, list[dict]] = {v: [] for v in variants}
    with tempfile.TemporaryDirectory(prefix="eed-bench-view-") as tmp:
        for r in range(args.repeats):  # interleaved: none, viewer, ..., none, viewer, ...
            for v in variants:
                runs[v].append(time_learner(v, args.samples, f"{tmp}/{v}-{r}", learn_options(args)))
    ratios = {}
    others = [v for v in variants if v != "none"]
    for v in (others if "none" in variants else []):
        mean = [a["step_interval"]["ms_mean"] / b["step_interval"]["ms_mean"]
                for a, b in zip(runs[v], runs["none"])]
        p99 = [a["step_interval"]["ms_p99"] / b["step_interval"]["ms_p99"]
               for a, b in zip(runs[v], runs["none"])]
        ratios[v] = {"step_ms_mean_per_repeat": [round(x, 3) for x in mean],
                     "step_ms_p99_per_repeat": [round(x, 3) for x in p99],
                     "step_ms_mean_median": round(float(np.median(mean)), 3)}
    summary = {}
    for v in others:
        summary[v] = {"step_ms_mean": [r["step_interval"]["ms_mean"] for r in runs[v]],
                      "step_ms_p99": [r["step_interval"]["ms_p99"] for r in runs[v]],
                      "server_scene_updates_per_s_moving": [r.get("scene_updates_per_s_moving")
                                                             for r in runs[v]]}
        if v.startswith("browser"):
            summary[v]["client_distinct_frames_per_s_moving"] = [
                r["client_moving"]["distinct_frames_per_s"] for r in runs[v]]
            summary[v]["client_renders_per_s_moving"] = [
                r["client_moving"]["renders_per_s"] for r in runs[v]]
            summary[v]["canvas"] = [r.get("canvas") for r in runs[v]]
    if "none" in variants:
        summary["none"] = {"step_ms_mean": [r["step_interval"]["ms_mean"] for r in runs["none"]],
                           "step_ms_p99": [r["step_interval"]["ms_p99"] for r in runs["none"]]}
    return {"benchmark": "view", "walker": "learn", "samples_s_per_variant": args.samples,
            "learn_options": learn_options(args), "repeats": args.repeats, "browser": dict(BROWSER), "load_before": load_before,
            "load_after": os.getloadavg(), "summary": summary, "results": runs,
            "ratio_vs_none": ratios}


def run_variant(name: str, walker, seconds: float) -> dict:
    """One variant with a stand-in walker: paced at 40 Hz, then as fast as it can; with a browser,
    the page's rates (:func:`viz.headless.client_meter`) over each mode."""
    from viz.app import ViewerApp
    from viz.headless import canvas_size, client_meter, page_clock
    from viz.sources import QueueSource

    source = QueueSource(f"bench {name}")
    app = ViewerApp(walker.model, source, port=0, verbose=False).start() if name != "none" else None
    out: dict = {}
    page = browser = None
    with contextlib.ExitStack() as stack:
        if app is not None:
            stack.callback(app.stop)
            connected, browser, page = stack.enter_context(browser_on(
                app.url, lambda: len(app.server.get_clients()), name.startswith("browser"),
                19 if name == "browser_nice" else 0, browser_args(name)))
            if connected is not None:
                out["client_connected"] = connected
        for mode, rate in (("paced", 1.0), ("max", 0.0)):
            updates0 = app.scene_updates if app else 0
            if page is not None:
                page_t0, cpu0, wall0 = page_clock(page), browser.cpu_seconds(), time.perf_counter()
            out[mode] = time_producer(walker, source.push, seconds, rate)
            if app is not None:
                out[mode]["scene_updates_per_s"] = round((app.scene_updates - updates0) / seconds, 1)
            if page is not None:  # what the page received and drew while the walker ran
                wall = time.perf_counter() - wall0
                out[mode]["client"] = client_meter(page, page_t0)
                out[mode]["browser_cpu_fraction"] = round((browser.cpu_seconds() - cpu0) / wall, 3)
                out[mode]["canvas"] = canvas_size(page)
        if app is not None:
            out["viewer_errors"] = len(app.errors)
    return out


def run(args: argparse.Namespace) -> int:
    variants = ["none", "viewer"] + (["viewer_thread"] if args.walker == "learn" else [])
    if args.browser:
        from viz.headless import chromium_available
        if not chromium_available():
            print("eed bench view: --browser needs /usr/bin/chromium (scripts/install-browser.sh)")
            return 2
        variants += ["browser", "browser_nice", "browser_noaa"] + (
            ["browser_thread"] if args.walker == "learn" else [])
    if args.variants is not None:
        chosen = [v.strip() for v in args.variants.split(",") if v.strip()]
        unknown = [v for v in chosen if v not in variants]
        if unknown or not chosen:
            print(f"eed bench view: --variants {args.variants!r}: choose from {','.join(variants)}"
                  + ("" if args.browser else " (the browser variants need --browser)"))
            return 2
        variants = chosen
    from viz.headless import parse_viewport, with_pixel_ratio
    try:
        parse_viewport(args.viewport)
        with_pixel_ratio("http://127.0.0.1", args.pixel_ratio)
    except ValueError as err:
        print(f"eed bench view: {err}")
        return 2
    BROWSER.update(viewport=args.viewport, pixel_ratio=args.pixel_ratio)
    try:
        learn_options(args)
    except ValueError as err:
        print(f"eed bench view: {err}")
        return 2
    if args.walker == "learn":
        print(json.dumps(run_learn(args, variants), indent=None if args.json else 1))
        return 0
    walker = make_walker(args.walker)
    results = {v: run_variant(v, walker, args.seconds) for v in variants}
    base = results.get("none")
    ratios = {}
    for v in ([v for v in variants if v != "none"] if base is not None else []):
        ratios[v] = {
            "paced_step_ms_mean": round(results[v]["paced"]["step_ms_mean"] / base["paced"]["step_ms_mean"], 3),
            "paced_step_ms_p99": round(results[v]["paced"]["step_ms_p99"] / base["paced"]["step_ms_p99"], 3),
            "max_steps_per_s": round(results[v]["max"]["steps_per_s"] / base["max"]["steps_per_s"], 3),
        }
    report = {"benchmark": "view", "walker": args.walker, "control_hz": 40,
              "seconds_per_mode": args.seconds, "results": results, "ratio_vs_none": ratios}
    print(json.dumps(report, indent=None if args.json else 1))
    return 0
