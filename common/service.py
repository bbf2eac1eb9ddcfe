"""The thin shell every service runs in: config, logging, bus, clean shutdown, idle loop."""
from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time

from common import config, keys, scheduling
from common.bus import Bus, RouterUnreachable
from common.clock import Clock
from common.log import Counters, setup
from common.messages import DecodeError, Header, SimEvent, Stats, decode, encode


class StartupError(Exception):
    """A setting or file the service cannot start with: main() logs it and exits, no traceback."""


def _settings_help(section: str | None) -> str:
    shared = ", ".join(f"{s}.{k}={v}" for s in ("timing", "camera") for k, v in config.DEFAULTS[s].items())
    items = [f"{k}={v}" for k, v in config.DEFAULTS.get(section or "", {}).items() if not isinstance(v, dict)]
    own = f"Settings (--set {section}.KEY=VALUE): {', '.join(items)}. " if items else ""
    return own + f"Shared: {shared}. Every setting with its unit and range: skyservo config show."


def parse(name: str, description: str, argv=None, extra=None, section: str | None = None
          ) -> tuple[dict, argparse.Namespace]:
    parser = argparse.ArgumentParser(prog=f"python -m {name}", description=description,
                                     epilog=_settings_help(section))
    config.add_arguments(parser)
    if extra:
        extra(parser)
    args = parser.parse_args(argv)
    return config.from_args(args), args


def set_from_signal(event: threading.Event) -> None:
    """Set `event` from a signal handler. Not event.set() itself: the handler runs on the main thread
    between two bytecodes, maybe inside event.wait() while it holds the event's lock, and set() would
    wait for that lock forever (seen: a SIGTERM hung perception 2 times in 60 beside two busy loops)."""
    threading.Thread(target=event.set, name="signal-wake", daemon=True).start()


class Service:
    def __init__(self, name: str, cfg: dict):
        self.name = name
        self.cfg = cfg
        self.log = setup(name)
        self.counters = Counters(self.log)
        self.clock = Clock(cfg["timing"]["mode"])
        self.bus = Bus(cfg, name, self.counters)
        self.running = True
        self._parent = os.getppid()  # a launcher that dies, even by SIGKILL, must not leave us flying
        self._events = self.bus.queue("launcher_event", SimEvent, 16)  # the one subscription to them
        self._pending: set[str] = set()  # launcher events other than reset, until the node takes them
        # what `skyservo health` asks for: the liveliness token and the stats queryable live on Zenoh's
        # threads and outlast a stuck main loop, so the loop's last turn and an input's wait are kept here
        self._loop_ns = time.monotonic_ns()
        self._waiting_ns = 0  # since when an input has waited for its frame (0: none waits)
        self._stats_q = self.bus.session.declare_queryable(keys.stats(cfg["vehicle"], name), self._answer_stats)
        signal.signal(signal.SIGTERM, self._stop)
        signal.signal(signal.SIGINT, self._stop)

    def took_input(self) -> None:
        """A node took an input that is to become a frame (its output); made_frame() when it has."""
        if not self._waiting_ns:
            self._waiting_ns = time.monotonic_ns()

    def made_frame(self) -> None:
        self._waiting_ns = 0

    def _health(self) -> dict:
        now, waiting = time.monotonic_ns(), self._waiting_ns
        return {"health.loop_age_ms": (now - self._loop_ns) // 1_000_000,
                "health.input_wait_ms": (now - waiting) // 1_000_000 if waiting else 0}

    def _answer_stats(self, query) -> None:
        health = self._health() if "health" in str(query.parameters) else {}
        msg = Stats(header=Header(self.cfg["vehicle"], 0, self.clock.now_ns(), self.name), service=self.name,
                    counters=self.counters.as_dict() | health, timings=self.counters.timing_summary(),
                    trace=self.counters.trace_dump() if "trace" in str(query.parameters) else {})
        # reply on our own key: replies to a wildcard query are consolidated per key
        query.reply(keys.stats(self.cfg["vehicle"], self.name), encode(msg))

    def _stop(self, *_):
        self.running = False
        set_from_signal(self.bus.wake)

    def _handle_events(self, reset) -> None:
        """A launcher 'reset' starts a new episode without restarting the process (bench reuse)."""
        for ev in self._events.drain():
            if ev.event == "reset":
                self._apply_reset(reset, ev.result)
            else:
                self._pending.add(ev.event)

    def took(self, event: str) -> bool:
        """Has the launcher sent `event` (e.g. the sim's start) since it was last taken?"""
        if event in self._pending:
            self._pending.discard(event)
            return True
        return False

    def _apply_reset(self, reset, payload: dict) -> None:
        targets, episode = payload.get("targets", [self.name]), payload.get("episode", 0)
        if not isinstance(targets, list):  # before `in`: a number there ended the loop, a string matched parts
            self.counters.reject("reset", f"targets must be a list of service names, got {targets!r:.80}")
            return
        if reset is None or self.name not in targets:
            return
        if isinstance(episode, bool) or not isinstance(episode, int) or episode < 0:
            self.counters.reject("reset", f"episode must be a whole number >= 0, got {episode!r:.80}")
            return
        try:
            self.clock.reset()
            reset(payload)
            self.counters.inc("resets")
            # the launcher waits for this episode number, not a count: a restarted process that
            # recovered the episode from the latch has counted one reset, not all of them
            self.counters.set("episode", episode)
            self.log.info("reset to episode %d", episode)
        except Exception as e:  # a bad reset must not kill the service: count it, stay up
            self.counters.reject("reset", f"{type(e).__name__}: {e}")

    def _recover_episode(self, reset) -> None:
        """A restarted process asks the launcher's latch for the episode it joins (method, scene):
        whatever it would otherwise have heard only once, before it existed."""
        if reset is None:
            return
        for reply in self.bus.ask("launcher_event", 1.0, f"service={self.name}"):
            if reply.ok is None:
                continue
            try:
                ev = decode(reply.ok.payload.to_bytes(), SimEvent)
            except DecodeError as e:
                self.counters.reject("launcher_latch", str(e))
                continue
            episode = ev.result.get("episode")
            if ev.event == "reset" and isinstance(episode, int) and not isinstance(episode, bool) and episode > 0:
                self.log.info("joining episode %s from the launcher's latch", ev.result.get("episode"))
                self._apply_reset(reset, ev.result)

    def spin(self, step, idle_s: float = 0.02, status_every_s: float = 10.0, reset=None) -> None:
        """Call step() until stopped. When it had nothing to do, sleep until a sample arrives, or at
        most idle_s: time-driven checks (watchdog, stale inputs) run at least that often."""
        self._recover_episode(reset)
        self.bus.announce()
        self.log.info("up (vehicle %s, router %s, %s)", self.cfg["vehicle"], self.cfg["zenoh"]["router"],
                      self.cfg["timing"]["mode"])
        last_status = time.monotonic()
        try:
            while self.running:
                self._loop_ns = time.monotonic_ns()
                self._handle_events(reset)
                try:
                    busy = step()
                except Exception as e:  # a bug or an input no check foresaw: count it, keep serving
                    self.counters.reject("step_error", f"{type(e).__name__}: {e}")
                    busy = False
                if not busy:
                    self.bus.wait(idle_s)
                if os.getppid() != self._parent:
                    self.log.warning("parent process %d is gone: stopping", self._parent)
                    break
                if time.monotonic() - last_status > status_every_s:
                    last_status = time.monotonic()
                    self.log.info("counters %s", self.counters.as_dict())
        finally:
            self.log.info("stopping; counters %s timings %s", self.counters.as_dict(), self.counters.timing_summary())
            self.bus.close()


def _fail(name: str, what: str, code: int = 1):
    """One line on stderr and a non-zero exit: what a person or a supervisor needs, no traceback."""
    print(f"{name}: {what}", file=sys.stderr, flush=True)
    raise SystemExit(code)


def main(name: str, module: str, description: str, make_node, argv=None, extra=None) -> None:
    """Entry point of every service: parse options, open the bus, build the node, spin its step().

    Any failure before the loop runs exits within the router's connect timeout: a process that
    half-started (a session open, a worker thread running) and then hung would look alive to a
    supervisor and never be restarted."""
    try:
        cfg, args = parse(module, description, argv, extra, section={"sim_bridge": "sim"}.get(name, name))
    except config.ConfigError as e:
        for line in e.lines[:-1]:
            print(f"{name}: bad config: {line}", file=sys.stderr)
        _fail(name, f"bad config: {e.lines[-1]}", 2)
    try:  # before the bus starts its threads: they inherit it
        scheduled = scheduling.apply(cfg, name)
    except scheduling.Refused as e:
        _fail(name, f"cannot start: {e}", 2)
    try:
        svc = Service(name, cfg)
    except RouterUnreachable as e:
        _fail(name, str(e))
    if scheduled:
        svc.log.info("scheduling: %s", scheduled)
    try:
        node = make_node(svc, args)
    except Exception as e:  # noqa: BLE001  (any start-up failure: a bad setting, file, scene or a bug)
        what = str(e) if isinstance(e, StartupError) else f"{type(e).__name__}: {e}"
        svc.bus.close()
        _fail(name, f"cannot start: {what}")
    try:
        svc.spin(node.step, reset=getattr(node, "reset", None))
    finally:
        if hasattr(node, "close"):  # threads and links a node owns (e.g. a MAVLink connection)
            node.close()
