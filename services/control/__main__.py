"""`python -m services.control`: the control service."""
from common.service import main
from services.control.node import Control

if __name__ == "__main__":
    main("control", "services.control", "Control: flow-synthesis visual servoing (radial flow x mask, interaction "
         "matrix from flow depth, CEM over vx, vy, vz, yaw rate) and GPS goal reaching. Policy settings: "
         "--set control.policy.<key>=<value>; `skyservo config show` lists every key with its unit, range "
         "and default.", lambda svc, args: Control(svc))
