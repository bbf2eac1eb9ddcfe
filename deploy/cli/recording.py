"""`skyservo record`, `skyservo replay`, `skyservo view` (docs/recording.md)."""
from __future__ import annotations

import threading
import time
from pathlib import Path

from common import config
from deploy.args import UsageError, positive

TOPICS_HELP = "key patterns below the vehicle (fnmatch, * crosses /), e.g. 'sensors/*' 'perception/*'"


def add_parsers(sub) -> dict:
    """Register record, replay and view; returns each command's function."""
    r = sub.add_parser("record", help="record one vehicle's topics into MCAP until Ctrl-C (or --duration)")
    r.add_argument("--out", required=True, help="the .mcap file (past --max-mb: <stem>_001.mcap, ...), or a folder "
                   "(ending in /) to get <vehicle>-<UTC time>.mcap in it")
    r.add_argument("--keep-mb", type=positive, default=None, help="with a folder: delete its oldest recordings "
                   "at start until the rest fit in this many MB (a vehicle's disk is finite)")
    r.add_argument("--topics", nargs="*", default=[], help=TOPICS_HELP + " (default: every topic)")
    r.add_argument("--max-mb", type=positive, default=1024.0, help="start a new file past this size [MB]")
    r.add_argument("--no-views", action="store_true", help="only the lossless channels, no Foxglove views "
                   "(less CPU: no JPEG encoding)")
    r.add_argument("--duration", type=positive, default=None, help="stop after this many seconds")
    p = sub.add_parser("replay", help="publish a recording's messages onto Zenoh again (or --summary, --plot)")
    p.add_argument("file", help="the recording (its first .mcap file)")
    p.add_argument("--topics", nargs="*", default=["sensors/*"], help=TOPICS_HELP + "; only the world's side is "
                   "ever published (sensors, sim truth, perception, the goal), never commands or requests")
    p.add_argument("--rate", type=positive, default=1.0, help="speed against the recorded times")
    p.add_argument("--lockstep", action="store_true", help="as fast as control answers each camera frame (the "
                   "services run with timing.mode lockstep); stamps as recorded")
    p.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    p.add_argument("--summary", action="store_true", help="print topics, counts, rates, time span and the "
                   "flight's result, publish nothing")
    p.add_argument("--plot", metavar="PNG", help="draw the flight (path, camera frames with mask, commands), "
                   "publish nothing")
    v = sub.add_parser("view", help="a Foxglove WebSocket server showing one vehicle's topics live")
    v.add_argument("--host", default="127.0.0.1", help="address to listen on")
    v.add_argument("--port", type=int, default=8765, help="port (0: a free one, printed)")
    v.add_argument("--duration", type=positive, default=None, help="stop after this many seconds")
    v.add_argument("--scene", help="a scene file: its buildings, and its origin as the world frame (a sim serves "
                   "them to the oracle only)")
    for q in (r, p, v):
        config.add_arguments(q)
    return {"record": record, "replay": replay, "view": view}


def _until(duration: float | None) -> None:
    """Sleep until Ctrl-C / SIGTERM (the CLI turns both into exceptions) or duration."""
    end = None if duration is None else time.monotonic() + duration
    try:
        while end is None or time.monotonic() < end:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass


def record(args, cfg) -> int:
    from deploy.recording.mcap_file import prune, segments
    from deploy.recording.recorder import Recorder, describe
    out, on_rotate = Path(args.out), None
    if args.out.endswith("/") or out.is_dir():
        folder = out
        folder.mkdir(parents=True, exist_ok=True)
        out = folder / f"{cfg['vehicle']}-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}.mcap"
        if args.keep_mb is not None:
            def on_rotate(_finished=None):  # at start and after every finished file: the disk stays in budget
                for f in prune(folder, args.keep_mb * 1e6, keep=frozenset(segments(out))):
                    print(f"deleted {f} (--keep-mb {args.keep_mb:g})", flush=True)
            on_rotate()
    elif args.keep_mb is not None:
        raise UsageError("--keep-mb needs --out to be a folder (ending in /)")
    try:
        rec = Recorder(cfg, out, topics=args.topics or None, views=not args.no_views,
                       max_bytes=int(args.max_mb * 1e6), on_rotate=on_rotate).start()
    except ValueError as e:
        raise UsageError(f"--topics: {e}") from None
    print(f"recording vehicle {cfg['vehicle']} from {cfg['zenoh']['router']} into {out}; Ctrl-C stops", flush=True)
    try:
        _until(args.duration)
    finally:  # SIGTERM arrives as SystemExit: the file is finished either way
        print(describe(rec.stop()), flush=True)
    return 0


def replay(args, cfg) -> int:
    from deploy.recording import reading
    if args.summary:
        print(reading.describe(reading.summary(args.file)))
        return 0
    if args.plot:
        from deploy.recording.plot import plot_flight
        print(plot_flight(args.file, Path(args.plot)))
        return 0
    from common.bus import open_session
    from deploy.recording.replay import Replayer
    if args.lockstep and args.loop:  # the stamps would go back to the start: every service would call them stale
        raise UsageError("--loop replays in real time only (--rate), not with --lockstep")
    reading.files_of(args.file)  # a missing file: one line before connecting
    stop = threading.Event()
    with open_session(cfg) as s:
        try:
            while True:
                counts = Replayer(s, cfg["vehicle"], args.file, args.topics, None if args.lockstep else args.rate,
                                  stop=stop).run()
                print("replayed: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())), flush=True)
                if not args.loop:
                    break
        except KeyboardInterrupt:
            stop.set()
    return 0


def view(args, cfg) -> int:
    from deploy.recording.view import LiveView
    scene = None
    if args.scene:
        from sim_bridge.scene import load_scene
        scene = load_scene(args.scene)
    lv = LiveView(cfg, args.host, args.port, scene=scene)
    print(f"Foxglove WebSocket server on ws://{args.host}:{lv.port} for vehicle {cfg['vehicle']} "
          "(Foxglove: Open connection -> Foxglove WebSocket; layout deploy/recording/foxglove/skyservo.json); "
          "Ctrl-C stops",
          flush=True)
    try:
        _until(args.duration)
    finally:
        counts = lv.stop()
        print("view: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())), flush=True)
    return 0
