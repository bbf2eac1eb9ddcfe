# skyservo on an edge companion computer: the one config file every process reads
# (/etc/skyservo/skyservo.yaml, given to each unit as SKYSERVO_CONFIG in skyservo.env).
#
# Precedence, as everywhere: the schema's defaults (common/settings/) <- this file <- environment
# (skyservo.env: SKYSERVO_ROUTER, SKYSERVO_TIMING, SKYSERVO__SECTION__KEY=...) <- --set.
# `skyservo config show --config /etc/skyservo/skyservo.yaml --long` prints every value in force, its
# source, unit and range; every process refuses a bad one at start, naming it. An editor with the YAML
# language server checks this file against the schema (`skyservo config schema -o FILE` writes it):
# yaml-language-server: $schema=../../docs/settings.schema.json
# Read as YAML 1.2: `yes` is a string, `1e-3` a number.

vehicle: uav1                      # the id in every key expression; one per vehicle on a shared router

zenoh:
  # the endpoint and the credentials: each unit's ZENOH_CONFIG=/etc/skyservo/secrets/<role>.json5
  # (tls/127.0.0.1:7447 unless the secrets were made with another --endpoint)
  # after this long without the router a service exits with one line and systemd starts it again
  connect_timeout_ms: 2000

timing:
  mode: realtime                   # a real vehicle has no lockstep: wall-clock time everywhere
  frame_period_s: 0.1              # camera period: 10 Hz (20 and 30 Hz are tested)
  stale_s: 0.3                     # control hovers when mask, flow, GPS or attitude is older

camera:                            # what the camera node publishes (undistorted, resized, RGB)
  width: 320
  height: 240
  hfov_deg: 90.0                   # used where no calibration is given; the node publishes the
                                   # intrinsics of its calibration file, scaled to width x height

perception:
  mask_backend: learned            # the network on the image alone (oracle needs the simulator's truth)
  inference: onnx                  # ONNX Runtime: no torch on the vehicle
  # the exported network; install.sh copies models/*.onnx here. The onnx runtime reads the .onnx
  # beside this path (a .pt name works too: the suffix is swapped).
  model_path: /opt/skyservo/share/skyservo/models/boc_saliency.onnx
  flow_preset: medium
  flow_scale: 1.0
  flow_decimate: 2
  # thread settings, for 4 cores shared by 5 processes: one OpenCV thread for DIS flow and one
  # ONNX Runtime thread for the mask, on two Python threads at once (concurrent). A second DIS
  # thread costs 50 % more CPU for 20 % less latency. OMP/OpenBLAS pools are pinned to 1 thread
  # in skyservo.env.
  threads: 1
  saliency_threads: 1
  concurrent: true

control:
  blind_distance_m: 0.3            # forward speed capped at blind_distance_m / measured latency
  policy:
    cruise_speed: 2.0              # m/s; the governor slows down further when latency grows

vehicle_io:
  backend: mavlink                 # the flight controller; `sim` is the simulator over Zenoh
  watchdog_s: 0.3                  # no valid command this long: hover setpoints
  max_command_age_s: 0.5
  # safety limits, applied before anything is sent: set them for the site
  max_vx: 3.0
  max_vy: 2.0
  max_vz: 1.0
  max_yaw_rate: 1.0
  min_alt_m: 2.0                   # never below this above home
  geofence_m: 1000.0               # never beyond this from home
  mavlink:
    # the link to the flight controller. Serial (PX4 TELEM2 / ArduPilot SERIAL2 at 921600 baud):
    url: /dev/ttyTHS1:921600       # Jetson UART; /dev/ttyAMA0:921600 on a Raspberry Pi, /dev/ttyACM0 over USB
    # UDP alternative (Ethernet autopilot, SITL, a MAVLink router such as mavlink-routerd):
    # url: udpin:0.0.0.0:14540     # we listen; the autopilot sends to this port
    # url: udpout:192.168.144.10:14540   # we send first to the autopilot's address
    baud: 921600                   # for a serial device given without :BAUD
    autopilot: px4                 # or ardupilot (GUIDED + arm + take-off to takeoff_alt_m)
    system_id: 1
    component_id: 191              # MAV_COMP_ID_ONBOARD_COMPUTER
    setpoint_hz: 20.0
    telemetry_hz: 20.0
    attitude_hz: 100.0             # ATTITUDE: a body camera's frames are rectified by it
    link_timeout_s: 2.0            # no autopilot heartbeat this long: stop commanding, its failsafe acts
    ack_timeout_s: 1.0
    ack_retries: 3
    takeoff_alt_m: 10.0            # ArduPilot only

# the router, perception, control, vehicle_io and the camera node ahead of everything else on the
# board for the CPU (the recorder, a shell, an update): real time at a low priority, below the
# kernel's own threads. Each unit's Nice= / CPUSchedulingPolicy= / CPUSchedulingPriority= say the
# same, so systemd sets it and the process only checks; change both together (a process that finds
# itself otherwise and may not change it refuses to start, naming the setting). Measured in docs/latency.md.
scheduling:
  policy: rr
  rt_priority: 1
  nice: -5                         # what counts if policy goes back to `other`
