import dataclasses

from common.service import main
from services.control.node import Control
from services.control.policy import PolicyConfig

if __name__ == "__main__":
    main("control", "services.control", "Control: flow-synthesis visual servoing (radial flow x mask, interaction "
         "matrix from flow depth, CEM over vx, vy, vz, yaw rate) and GPS goal reaching. Policy settings: "
         "--set control.policy.<field>=<value> with the fields of services.control.policy.PolicyConfig: "
         + ", ".join(f"{f.name}={f.default}" for f in dataclasses.fields(PolicyConfig)) + ".",
         lambda svc, args: Control(svc))
