"""`skyservo view`: one vehicle's topics live in Foxglove, over foxglove-sdk's WebSocket server.

The same conversion as the recording's view channels (views.py), so a live flight and a recorded
one look alike (the layout in deploy/recording/foxglove/). Zenoh's callback keeps only the newest message per
topic (a viewer must never hold the flight back, and a slow browser must not grow a backlog); one
thread converts and logs. What was replaced before it was shown is counted (`replaced.<topic>`).
"""
from __future__ import annotations

import collections
import functools
import threading

import foxglove
from foxglove.websocket import ServerListener

from common import keys, topics
from common.bus import open_session
from common.messages import DecodeError, SceneInfo, decode
from deploy.recording.views import Views, schema_of

SHOWN = ("image", "mask", "flow", "gps", "attitude", "odometry", "vehicle_state", "command", "vehicle_status",
         "launcher_event")


class _Listener(ServerListener):
    def __init__(self):
        self.subscribed: set[str] = set()

    def on_subscribe(self, client, channel) -> None:
        self.subscribed.add(channel.topic)

    def on_unsubscribe(self, client, channel) -> None:
        self.subscribed.discard(channel.topic)


class LiveView:
    def __init__(self, cfg: dict, host: str = "127.0.0.1", port: int = 8765, session=None, scene=None):
        """`scene` (a sim_bridge Scene): its buildings and origin, for a vehicle whose sim does not serve them."""
        self.cfg, self.vehicle = cfg, cfg["vehicle"]
        self.ctx = foxglove.Context()
        self.listener = _Listener()
        self.server = foxglove.start_server(name=f"skyservo {self.vehicle}", host=host, port=port, context=self.ctx,
                                            server_listener=self.listener)
        self.port = self.server.port
        self.views = Views()
        self.scene = scene
        self.channels: dict[str, foxglove.Channel] = {}
        self.counts: collections.Counter = collections.Counter()
        self._latest: dict[str, tuple] = {}
        self._order: collections.deque = collections.deque()
        self._cv = threading.Condition()
        self._stopping = False
        self._own_session = session is None
        self.session = session if session is not None else open_session(cfg)
        self._thread = threading.Thread(target=self._run, name="view", daemon=True)
        self._thread.start()
        # one subscriber per key, by name: what the access control allows a reader (see recorder.py)
        self._subs = [self.session.declare_subscriber(keys.key(self.vehicle, t), functools.partial(self._on_sample, t))
                      for t in SHOWN]

    def _on_sample(self, topic: str, sample) -> None:
        with self._cv:
            if topic in self._latest:
                self.counts[f"replaced.{topic}"] += 1
            else:
                self._order.append(topic)
            self._latest[topic] = sample.payload.to_bytes()
            self._cv.notify()

    def _channel(self, name: str, msg) -> foxglove.Channel:
        ch = self.channels.get(name)
        if ch is None:
            sname, senc, sdata, menc = schema_of(msg)
            ch = self.channels[name] = foxglove.Channel(name, schema=foxglove.Schema(name=sname, encoding=senc,
                                                                                       data=sdata),
                                                        message_encoding=menc, context=self.ctx)
        return ch

    def _scene(self) -> None:
        if self.scene is not None:
            from sim_bridge.scene import scene_info
            o = self.scene.origin
            for name, msg in self.views.scene(scene_info(self.scene, self.vehicle), (o.lat, o.lon, o.alt)):
                self._channel(name, msg).log(msg.encode())
            return
        try:
            for reply in self.session.get(keys.key(self.vehicle, "scene"), timeout=1.0):
                if reply.ok is not None:
                    for name, msg in self.views.scene(decode(reply.ok.payload.to_bytes(), SceneInfo)):
                        self._channel(name, msg).log(msg.encode())
                    return
        except Exception:  # no sim, or no right to ask it: no buildings
            self.counts["scene_unavailable"] += 1

    def _run(self) -> None:
        self._scene()
        while True:
            with self._cv:
                while not self._order and not self._stopping:
                    self._cv.wait()
                if self._stopping:
                    return
                topic = self._order.popleft()
                payload = self._latest.pop(topic)
            try:
                msg = decode(payload, topics.TOPICS[topic].type)
            except DecodeError:
                self.counts[f"invalid.{topic}"] += 1
                continue
            try:
                for name, view in self.views.feed(topic, msg):
                    self._channel(name, view).log(view.encode())
                    self.counts[f"shown.{name}"] += 1
            except Exception as e:  # one message the views cannot draw: counted, the view goes on
                self.counts[f"error.{topic}.{type(e).__name__}"] += 1

    def stop(self) -> dict:
        for sub in self._subs:
            sub.undeclare()
        with self._cv:
            self._stopping = True
            self._cv.notify()
        self._thread.join()
        self.server.stop()
        if self._own_session:
            self.session.close()
        return dict(self.counts)

