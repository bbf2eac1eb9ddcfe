from common.service import Service, parse
from services.control.node import Control


def main(argv=None):
    cfg, _ = parse("services.control", "Control: flow-synthesis visual servoing (radial flow x mask, interaction "
                   "matrix from flow depth, CEM over vx, vy, vz, yaw rate) and GPS goal reaching. Policy settings: "
                   "--set control.policy.<field>=<value> (fields of services.control.policy.PolicyConfig).", argv)
    svc = Service("control", cfg)
    node = Control(svc)
    svc.spin(node.step)


if __name__ == "__main__":
    main()
