"""``eed view``: the live browser view (viser) of a saved run or of a demo producer.

* ``eed view --replay DIR`` plays a run saved in the ``eed-replay-1`` format (:mod:`viz.sources`)
  or an ``eed learn --out DIR`` run directory.
* ``eed view --demo [--walker toy|replica-stand|replica-scripted]`` runs a producer in its own
  thread at 40 Hz: the MuJoCo replica of :mod:`eed.sim` standing (default) or running the No-pMPC
  theoretical controls (:mod:`viz.replica`), or the toy of :mod:`viz.toy`.

Binds 127.0.0.1 unless ``--host`` says otherwise (with a warning), prints the URL, takes ``--port``
(a busy port moves to the next free one: the printed URL is the real one) and ``--max-seconds``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import mujoco


def add_server_arguments(parser: argparse.ArgumentParser) -> None:
    """``--host``, ``--port`` and ``--max-seconds``, shared with ``eed learn --view``."""
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to bind (default 127.0.0.1; anything else is reachable by others)")
    parser.add_argument("--port", type=int, default=8080,
                        help="port (default 8080; if busy the next free one is used and printed)")
    parser.add_argument("--max-seconds", type=float, default=None,
                        help="stop by itself after this many seconds (for tests and CI)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--replay", type=Path, metavar="DIR",
                      help="a saved run: eed-replay-1 (viz.sources) or an eed learn --out directory")
    what.add_argument("--demo", action="store_true",
                      help="a producer stepped at 40 Hz in its own thread (see --walker)")
    parser.add_argument("--walker", default="replica-stand",
                        choices=("toy", "replica-stand", "replica-scripted"),
                        help="--demo: the toy of viz.toy, or the MuJoCo replica (eed.sim) standing "
                             "or running the No-pMPC theoretical controls (Sec. V-A2); default %(default)s")
    parser.add_argument("--latency", type=float, default=0.0, metavar="MS",
                        help="--demo with the replica: command latency d, ms (the command computed from a frame "
                             "acts d later; u* walks up to ~5 ms and falls from ~10 ms)")
    parser.add_argument("--speed", type=float, default=1.0, help="replay speed (x real time)")
    parser.add_argument("--loop", action="store_true", help="replay: start over at the end")
    add_server_arguments(parser)


def replay_model(source) -> mujoco.MjModel:
    """The model a replay was recorded with: ``model.xml`` in the run; for an ``eed learn`` run the
    replica of its config; else the toy's."""
    from viz.sources import LEARN_RUN_FORMAT

    path = source.model_xml_path
    if path is not None:
        return mujoco.MjModel.from_xml_path(str(path))
    if source.meta["format"] == LEARN_RUN_FORMAT:
        from eed.learning.mbrl import make_env
        from eed.learning.rundir import RunDir
        return make_env(RunDir(source.run_dir).config()).model
    from viz.toy import toy_model
    print("eed view: the run has no model.xml; showing the viewer's toy model", file=sys.stderr)
    return toy_model()


def run(args: argparse.Namespace) -> int:
    from viz.app import ViewerApp
    from viz.sources import ReplaySource

    if args.demo:
        return run_demo(args)
    try:
        source = ReplaySource(args.replay, speed=args.speed, loop=args.loop)
    except (FileNotFoundError, ValueError) as exc:
        print(f"eed view: {exc}", file=sys.stderr)
        return 2
    app = ViewerApp(replay_model(source), source, host=args.host, port=args.port)
    return app.run(args.max_seconds)


def run_demo(args: argparse.Namespace) -> int:
    from viz.toy import start_demo

    if args.walker == "toy":
        walker, name = None, "demo (toy walker)"
    else:
        from viz.replica import ReplicaWalker
        mode = args.walker.split("-", 1)[1]
        walker, name = ReplicaWalker(mode, command_latency=args.latency), f"demo (replica, {mode}, d = {args.latency:g} ms)"
    demo = start_demo(host=args.host, port=args.port, verbose=True, walker=walker, name=name)
    try:
        code = demo.app.run(args.max_seconds)
    finally:
        demo.producer.stop()
    if demo.producer.error is not None:
        print(f"eed view: the producer failed: {demo.producer.error!r}", file=sys.stderr)
        code = 1
    return code
