"""Control service: flow-synthesis visual servoing (pure numpy core, no middleware).

Only the light algorithm pieces are re-exported here so that importing the package
never pulls in zenoh or other transport code.
"""
from services.control.radial import desired_flow, radial_flow

__all__ = ["radial_flow", "desired_flow"]
