from common.service import main
from sim_bridge.node import Sim


def _options(p):
    p.add_argument("--scene", help="scene file (.yaml/.yml/.json); default: config sim.scene")
    p.add_argument("--out", help="directory for trajectory.csv, result.json, scene.yaml")
    p.add_argument("--autostart", action="store_true", help="start flying at once instead of waiting for the "
                   "launcher's start event")


def _make(svc, args):
    scene = args.scene or svc.cfg["sim"]["scene"]
    if not scene:
        raise SystemExit("sim_bridge: give --scene FILE (or config sim.scene)")
    return Sim(svc, scene, args.out or svc.cfg["sim"]["out"], autostart=args.autostart or svc.cfg["sim"]["autostart"])


if __name__ == "__main__":
    main("sim_bridge", "sim_bridge", "sim_bridge: pybullet city, vehicle, camera, GPS and attitude over Zenoh; "
         "lockstep or real time. Config section `sim`.", _make, extra=_options)
