"""The avoidance laws, one per module, each a base.Law with its own settings section. LAWS is the
one list of methods: control.policy.method names one of them, and the bench and the CLI offer
these. To add a law: a module here with its Law subclass, its settings in common/settings/policy.py
(new control.policy keys, named for the law as flow_balance's fb_*: every key has one owner, the
shared rules or one law; added to METHODS, LAW_SETTINGS and PolicySettings there), and one entry
below."""
from services.control.laws.base import Law
from services.control.laws.depth_reactive import DepthReactive
from services.control.laws.flow_balance import FlowBalance
from services.control.laws.fsvs import Fsvs
from services.control.laws.radial_flow_balance import RadialFlowBalance

LAWS: dict[str, type[Law]] = {law.name: law for law in (Fsvs, FlowBalance, RadialFlowBalance, DepthReactive)}
METHODS = tuple(LAWS)
