"""The simulated camera in a process of its own, for real time.

pybullet holds the GIL while it renders (15-25 ms a frame), so in one process a setpoint that
arrived during a render waited for it before the sim could even see it: the simulated
autopilot applied commands late by up to a render. Here the sim's main process waits on a pipe
(GIL released) while another process renders the same world (the World is deterministic from
scene and seed), so arrival stamps, and the physics integrated from them, stay true.
"""
from __future__ import annotations

import multiprocessing

from common.camera import Intrinsics


def _serve(conn, scene, seed: int, intr: tuple) -> None:
    from sim_bridge.camera import Camera
    from sim_bridge.world import World
    world, camera = World(scene, seed=seed), Camera(Intrinsics(*intr))
    try:
        while True:
            try:
                job = conn.recv()
            except EOFError:  # the sim is gone, even by SIGKILL: stop with it
                return
            if job is None:
                return
            conn.send(camera.render(world, *job))
    finally:
        world.close()


class RenderProcess:
    """Same call as Camera.render(world, pos, yaw, roll, pitch, up_tilt) -> (rgb, depth_m, labels), in another
    process."""

    def __init__(self, scene, seed: int, intr: Intrinsics):
        ctx = multiprocessing.get_context("spawn")  # never fork a process that holds a Zenoh session
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(child, scene, seed, (intr.w, intr.h, intr.fx, intr.fy,
                                                                           intr.cx, intr.cy)), daemon=True)
        self._proc.start()
        child.close()

    def render(self, _world, pos_enu, yaw_enu: float, roll: float = 0.0, pitch: float = 0.0, up_tilt: float = 0.0):
        self._conn.send(([float(v) for v in pos_enu], float(yaw_enu), float(roll), float(pitch), float(up_tilt)))
        try:
            return self._conn.recv()
        except EOFError:
            raise RuntimeError(f"the render process died (exit code {self._proc.exitcode})") from None

    def close(self) -> None:
        try:
            self._conn.send(None)
        except OSError:
            pass
        self._proc.join(5)
        if self._proc.is_alive():
            self._proc.kill()
        self._conn.close()
