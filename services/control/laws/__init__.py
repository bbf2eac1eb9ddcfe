"""Avoidance laws, one per file, each with its own settings dataclass, behind one Protocol
(base.AvoidanceLaw). The Policy (services/control/policy.py) keeps mode switching and goal
reaching, and builds the law that `control.policy.method` names."""
from services.control.laws.base import AvoidanceLaw
from services.control.laws.depth_reactive import DepthReactive
from services.control.laws.flow_balance import FlowBalance
from services.control.laws.fsvs import Fsvs
from services.control.laws.radial_flow_balance import RadialFlowBalance

LAWS: dict[str, type[AvoidanceLaw]] = {law.name: law for law in (Fsvs, FlowBalance, RadialFlowBalance, DepthReactive)}
