from common.service import Service, parse
from services.vehicle_io.node import VehicleIO


def main(argv=None):
    cfg, _ = parse("services.vehicle_io", "vehicle_io: clamps control's velocity commands, runs the watchdog "
                   "(hover on silence) and forwards setpoints to the vehicle backend (env SKYSERVO__VEHICLE_IO__"
                   "BACKEND). Config section `vehicle_io`.", argv)
    svc = Service("vehicle_io", cfg)
    node = VehicleIO(svc)
    svc.spin(node.step)


if __name__ == "__main__":
    main()
