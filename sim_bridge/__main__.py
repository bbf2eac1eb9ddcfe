from common.service import Service, parse
from sim_bridge.node import Sim


def _extra(p):
    p.add_argument("--scene", help="scene file (.yaml/.yml/.json); default: config sim.scene")
    p.add_argument("--out", help="directory for trajectory.csv, result.json, scene.yaml")
    p.add_argument("--autostart", action="store_true", help="start flying at once instead of waiting for the "
                   "launcher's start event")


def main(argv=None):
    cfg, args = parse("sim_bridge", "sim_bridge: pybullet city, vehicle, camera, GPS and attitude over Zenoh; "
                      "lockstep or real time. Config section `sim`.", argv, _extra)
    if args.autostart:
        cfg["sim"]["autostart"] = True
    scene = args.scene or cfg["sim"]["scene"]
    if not scene:
        raise SystemExit("sim_bridge: give --scene FILE (or config sim.scene)")
    svc = Service("sim_bridge", cfg)
    node = Sim(svc, scene, args.out or cfg["sim"]["out"])
    svc.spin(node.step)


if __name__ == "__main__":
    main()
