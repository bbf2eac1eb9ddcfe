"""`python -m sim_bridge`: the simulator standing in for the world."""
from common.service import main
from sim_bridge.node import Sim


def _options(p):
    p.add_argument("--scene", help="scene file (.yaml/.yml/.json); default: config sim.scene")
    p.add_argument("--out", help="directory for trajectory.csv, result.json, scene.yaml; a reset may name a run "
                   "folder under it, never one elsewhere (without --out or sim.out nothing is written)")
    p.add_argument("--autostart", action="store_true", help="start flying at once instead of waiting for the "
                   "launcher's start event")
    p.add_argument("--mavlink", metavar="URL", help="behave like a PX4 autopilot on this MAVLink link (e.g. "
                   "udpout:127.0.0.1:14540 or udpin:0.0.0.0:14540) and fly its setpoints in real time; sets "
                   "sim.mavlink")


def _make(svc, args):
    scene = args.scene or svc.cfg["sim"]["scene"]
    if not scene:
        raise SystemExit("sim_bridge: give --scene FILE (or config sim.scene)")
    if args.mavlink:
        svc.cfg["sim"]["mavlink"] = args.mavlink
    return Sim(svc, scene, args.out or svc.cfg["sim"]["out"], autostart=args.autostart or svc.cfg["sim"]["autostart"])


def run(argv=None) -> None:
    main("sim_bridge", "sim_bridge", "sim_bridge: pybullet city, vehicle, camera, GPS and attitude over Zenoh; "
         "lockstep or real time, or a PX4 autopilot on a MAVLink link (--mavlink). Config section `sim`.", _make,
         argv=argv, extra=_options)


if __name__ == "__main__":
    run()
