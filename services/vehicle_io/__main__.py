"""`python -m services.vehicle_io`: the only process that talks to the vehicle."""
from common.service import main
from services.vehicle_io.node import VehicleIO

if __name__ == "__main__":
    main("vehicle_io", "services.vehicle_io", "vehicle_io: clamps control's velocity commands, runs the watchdog "
         "(hover on silence), applies the altitude floor and geofence, and forwards setpoints to the vehicle backend "
         "(vehicle_io.backend: sim, or mavlink for a PX4 / ArduPilot autopilot). "
         "Config section `vehicle_io`.", lambda svc, args: VehicleIO(svc))
