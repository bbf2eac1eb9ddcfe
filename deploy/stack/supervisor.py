"""Restart dead services with backoff; give up after too many deaths in a window.

The vehicle needs no help while a link is missing: every consumer's watchdog hovers it. What a
supervisor adds is the way back: the restarted process recovers what it heard only once (goal,
episode) from the launcher's latch and the chain closes again. Crash loops are bounded: a service
that keeps dying is a bug or a broken install, and flying on with it would only hide that.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass


@dataclass
class RestartPolicy:
    max_restarts: int = 5  # deaths of one service within window_s before the supervisor gives up
    window_s: float = 120.0
    backoff_s: float = 0.25  # the first restart waits this long, each further one in the window twice as long
    backoff_max_s: float = 8.0

    def delay(self, recent: int) -> float:
        return min(self.backoff_max_s, self.backoff_s * 2 ** max(0, recent - 1))


class Supervisor:
    """Watches `names` in a running Stack from a thread of its own.

    `respawn(name)` starts the process again; `on_event(dict)` hears every exit, restart and the
    give-up. Processes not in `names` (the simulator: it is the world) are not restarted."""

    def __init__(self, procs: dict, names, respawn, policy: RestartPolicy, on_event, period_s: float = 0.1):
        self.procs, self.names, self.respawn = procs, tuple(names), respawn
        self.policy, self.on_event = policy, on_event
        self.period_s = period_s
        self.restarts: dict[str, int] = {n: 0 for n in self.names}
        self.gave_up: str | None = None
        self._deaths: dict[str, list[float]] = {n: [] for n in self.names}
        self._due: dict[str, float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="supervisor", daemon=True)
        self.lock = threading.Lock()  # held while a process is replaced: Stack.stop must not race it

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=30)

    def _run(self) -> None:
        while not self._stop.wait(self.period_s) and self.gave_up is None:
            now = time.monotonic()
            for name in self.names:
                if name in self._due:
                    if now >= self._due[name]:
                        self._restart(name)
                    continue
                p = self.procs.get(name)
                if p is not None and p.poll() is not None:
                    self._died(name, p.returncode, now)

    def _died(self, name: str, code: int, now: float) -> None:
        deaths = [t for t in self._deaths[name] if now - t < self.policy.window_s] + [now]
        self._deaths[name] = deaths
        self.on_event({"event": "exited", "service": name, "code": code})
        if len(deaths) > self.policy.max_restarts:
            self.gave_up = (f"{name} exited {len(deaths)} times within {self.policy.window_s:.0f} s "
                            f"(last code {code}): giving up")
            self.on_event({"event": "gave_up", "service": name, "reason": self.gave_up})
            return
        delay = self.policy.delay(len(deaths))
        self._due[name] = now + delay
        self.on_event({"event": "restart_scheduled", "service": name, "in_s": round(delay, 3)})

    def _restart(self, name: str) -> None:
        del self._due[name]
        with self.lock:
            if self._stop.is_set():
                return
            try:
                self.respawn(name)
            except Exception as e:  # noqa: BLE001  (a failed spawn counts as one more death)
                self.on_event({"event": "respawn_failed", "service": name, "error": f"{type(e).__name__}: {e}"})
                self._died(name, -1, time.monotonic())
                return
        self.restarts[name] += 1
        self.on_event({"event": "restarted", "service": name, "attempt": self.restarts[name]})

    def summary(self) -> dict:
        return {"restarts": dict(self.restarts), "gave_up": self.gave_up}
