"""`python -m services.control`: the control service."""
from common.service import main
from services.control.node import Control
from services.control.policy import setting_defaults

if __name__ == "__main__":
    main("control", "services.control", "Control: flow-synthesis visual servoing (radial flow x mask, interaction "
         "matrix from flow depth, CEM over vx, vy, vz, yaw rate) and GPS goal reaching. Policy settings: "
         "--set control.policy.<key>=<value>, the keys of services.control.policy.PolicyConfig and of each "
         "law's settings in services/control/laws/: "
         + ", ".join(f"{k}={v}" for k, v in setting_defaults().items()) + ".",
         lambda svc, args: Control(svc))
