# The compose stack: a Zenoh router and one container per service, each in its own network
# namespace, reaching the router by name (tls/router:7447): the multi-host layout on one machine.
# Secure by default: mutual TLS, passwords and the router's generated access control, each
# container holding only its own role's certificate, key and config (compose secrets under
# /run/secrets). Make them once (make compose-test does it when they are missing):
#
#   skyservo secrets init out/compose/secrets --endpoint tls/router:7447 --listen tls/0.0.0.0:7447 \
#       --installed-at /run/secrets --san localhost
#   docker compose up -d && docker compose logs -f mission     # profile sim (.env: COMPOSE_PROFILES=sim)
#   COMPOSE_PROFILES=vehicle SKYSERVO_TIMING=realtime MAVLINK_URL=udpin:0.0.0.0:14540 docker compose up -d
#   make compose-test                                           # build, fly, judge, down (Compose v2 here)
#
# Profiles: `sim` (the default, see .env): sim_bridge + vehicle_io (sim backend) + a one-shot
# `mission` that publishes the scene's goal, starts the episode, writes result.json,
# trajectory.csv, trajectory.png and scene.yaml into ${SKYSERVO_OUT:-./out/compose} and exits 0 on
# success. `vehicle`: vehicle_io's MAVLink backend (MAVLINK_URL) and the camera node, no simulator;
# send the goal with `skyservo goto` and `skyservo engage` (--zenoh-config DIR/operator.json5).
# router, perception and control run in both.
# Images: deploy/docker/Dockerfile, one target per role (BASE_IMAGE build argument), run as uid 10001;
# no secret is ever built into one. The mission starts once every service is healthy (depends_on
# service_healthy). podman-compose 1.0.3 (Debian 12) knows no profiles and waits for no health: name
# the services (deploy/compose/compose_test.sh), and give SKYSERVO_SECRETS as an absolute path.
x-skyservo: &skyservo
  # the images' own unprivileged user (deploy/docker/Dockerfile); SKYSERVO_UID=$(id -u) runs them as you,
  # so that a mounted out/ and the secrets (mode 0600) of a non-root host user stay readable
  user: &user "${SKYSERVO_UID:-10001}:${SKYSERVO_GID:-10001}"
  environment: &environment
    SKYSERVO_CONFIG: /etc/skyservo/skyservo.yaml
    SKYSERVO_VEHICLE: ${SKYSERVO_VEHICLE:-uav1}
    SKYSERVO_TIMING: ${SKYSERVO_TIMING:-lockstep}
    # each service's ZENOH_CONFIG is its own role's /run/secrets/<role>.json5 (its endpoint: tls/router:7447)
  volumes: &volumes
    - ./deploy/compose/skyservo.yaml:/etc/skyservo/skyservo.yaml:ro
    - ./scenes:/app/scenes:ro
  restart: unless-stopped
  depends_on: &on_router
    router:
      condition: service_healthy
  # logs: every service writes to stdout/stderr (`docker compose logs SERVICE`)

# every image from one Dockerfile; host networking: pip reaches the index, nothing else is needed
x-build: &build
  context: .
  dockerfile: deploy/docker/Dockerfile
  network: host
  args: {BASE_IMAGE: "${BASE_IMAGE:-python:3.11-slim}"}

# `skyservo health SERVICE` asks the service itself (not its liveliness token, which outlives a hung
# process) and fails when its main loop or its newest frame is stalled past 15 s (deploy/stack/mission.py);
# its Zenoh part is bounded by --timeout 4. `timeout` bounds the whole check process, whose Python start-up
# alone took up to 6.9 s on 2 loaded cores during a flight (docs/deployment.md)
x-health: &health
  interval: 10s
  timeout: 10s
  retries: 3
  start_period: 60s

services:
  router:
    image: localhost/skyservo/router:latest
    user: *user
    build: {<<: *build, target: router}
    # refuses to listen beyond loopback without TLS, authentication and a default-deny ACL
    command: ["python", "-m", "deploy.stack.router", "--config", "/run/secrets/router.json5"]
    volumes:
      - ./deploy/compose/skyservo.yaml:/etc/skyservo/skyservo.yaml:ro   # for its healthcheck
    secrets: [ca.crt, router.crt, router.key, router.json5, passwords.txt,
              monitor.crt, monitor.key, monitor.json5]                 # monitor: the healthcheck's identity
    environment: *environment
    ports: ["${ROUTER_PORT:-7447}:7447"]   # services on other hosts connect here: tls/<this host>:7447
    restart: unless-stopped
    # the vehicle-side chain (router, perception, control, vehicle_io, camera) gets twice the CPU of
    # the rest (1024) when the host is busy; the sim is the world and keeps the default. The images run
    # unprivileged: the scheduling: settings (nice, rr) stay off here (docs/latency.md)
    cpu_shares: 2048
    healthcheck:
      <<: *health
      test: ["CMD-SHELL", "skyservo health router --timeout 4 --zenoh-config /run/secrets/monitor.json5
             --router tls/127.0.0.1:7447"]

  perception:
    <<: *skyservo
    image: localhost/skyservo/perception:latest
    build: {<<: *build, target: perception}
    command: ["python", "-m", "services.perception"]
    cpu_shares: 2048
    environment: {<<: *environment, ZENOH_CONFIG: /run/secrets/perception.json5}
    secrets: [ca.crt, perception.crt, perception.key, perception.json5]
    healthcheck: {<<: *health, test: ["CMD-SHELL", "skyservo health perception --timeout 4"]}

  control:
    <<: *skyservo
    image: localhost/skyservo/control:latest
    build: {<<: *build, target: control}
    command: ["python", "-m", "services.control"]
    cpu_shares: 2048
    environment: {<<: *environment, ZENOH_CONFIG: /run/secrets/control.json5}
    secrets: [ca.crt, control.crt, control.key, control.json5]
    healthcheck: {<<: *health, test: ["CMD-SHELL", "skyservo health control --timeout 4"]}

  # --- profile sim: the simulator closes the loop ----------------------------------------------------
  sim_bridge:
    <<: *skyservo
    profiles: [sim]
    image: localhost/skyservo/sim:latest
    build: {<<: *build, target: sim}
    command: ["python", "-m", "sim_bridge", "--scene", "/app/scenes/${SKYSERVO_SCENE:-default.yaml}", "--out", "/out"]
    environment: {<<: *environment, ZENOH_CONFIG: /run/secrets/sim_bridge.json5}
    secrets: [ca.crt, sim_bridge.crt, sim_bridge.key, sim_bridge.json5]
    volumes:
      - ./deploy/compose/skyservo.yaml:/etc/skyservo/skyservo.yaml:ro
      - ./scenes:/app/scenes:ro
      - ${SKYSERVO_OUT:-./out/compose}:/out        # trajectory.csv, result.json, scene.yaml
    # the sim is the world: one episode per start. A crash ends the running mission (the sim's token
    # goes); the restarted sim waits for the next one (`docker compose run mission`)
    restart: on-failure
    healthcheck: {<<: *health, test: ["CMD-SHELL", "skyservo health sim_bridge --timeout 4"]}

  vehicle_io:
    <<: *skyservo
    profiles: [sim]
    image: localhost/skyservo/vehicle_io:latest
    build: {<<: *build, target: vehicle_io}
    command: ["python", "-m", "services.vehicle_io"]
    cpu_shares: 2048
    environment: {<<: *environment, ZENOH_CONFIG: /run/secrets/vehicle_io.json5}
    secrets: [ca.crt, vehicle_io.crt, vehicle_io.key, vehicle_io.json5]
    healthcheck: {<<: *health, test: ["CMD-SHELL", "skyservo health vehicle_io --timeout 4"]}

  mission:
    <<: *skyservo
    profiles: [sim]
    image: localhost/skyservo/mission:latest
    build: {<<: *build, target: mission}
    command: ["skyservo", "mission", "--scene", "/app/scenes/${SKYSERVO_SCENE:-default.yaml}", "--out", "/out",
              "--timeout", "${MISSION_TIMEOUT:-900}", "--record", "/out/flight.mcap",
              # compose starts it once every service is healthy (depends_on below): their tokens are
              # up, so a short check; podman-compose waits for nothing and gives it 120 s
              "--wait", "${MISSION_WAIT:-10}"]
    environment: {<<: *environment, ZENOH_CONFIG: /run/secrets/operator.json5}
    secrets: [ca.crt, operator.crt, operator.key, operator.json5]
    volumes:
      - ./deploy/compose/skyservo.yaml:/etc/skyservo/skyservo.yaml:ro
      - ./scenes:/app/scenes:ro
      - ${SKYSERVO_OUT:-./out/compose}:/out        # the sim's folder: the mission judges its trajectory.csv
    restart: "no"                                   # one-shot: its exit code is the flight's verdict
    depends_on:
      router: {condition: service_healthy}
      sim_bridge: {condition: service_healthy}
      perception: {condition: service_healthy}
      control: {condition: service_healthy}
      vehicle_io: {condition: service_healthy}

  # --- profile vehicle: a real (or SITL) flight controller, a real camera, no simulator -------------
  vehicle_io_mavlink:
    <<: *skyservo
    profiles: [vehicle]
    image: localhost/skyservo/vehicle_io:latest
    command: ["python", "-m", "services.vehicle_io"]
    cpu_shares: 2048
    environment:
      <<: *environment
      ZENOH_CONFIG: /run/secrets/vehicle_io.json5
      SKYSERVO_TIMING: ${SKYSERVO_TIMING:-realtime}
      SKYSERVO__vehicle_io__backend: mavlink
      # serial:/dev/ttyACM0 (add it under devices), udpin:0.0.0.0:14540, tcp:HOST:5760
      SKYSERVO__vehicle_io__mavlink__url: ${MAVLINK_URL:-udpin:0.0.0.0:14540}
      SKYSERVO__vehicle_io__mavlink__autopilot: ${MAVLINK_AUTOPILOT:-px4}
    secrets: [ca.crt, vehicle_io.crt, vehicle_io.key, vehicle_io.json5]
    ports: ["${MAVLINK_UDP_PORT:-14540}:14540/udp"]
    # devices: ["/dev/ttyACM0:/dev/ttyACM0"]
    healthcheck: {<<: *health, test: ["CMD-SHELL", "skyservo health vehicle_io --timeout 4"]}

  camera:
    <<: *skyservo
    profiles: [vehicle]
    image: localhost/skyservo/perception:latest     # OpenCV is in the perception image
    cpu_shares: 2048
    command: ["python", "-m", "services.vehicle_io.camera", "--source", "${CAMERA_SOURCE:-0}",
              "--calibration", "${CAMERA_CALIBRATION:-services/vehicle_io/calibration/sim_320x240.yaml}"]
    environment:
      <<: *environment
      ZENOH_CONFIG: /run/secrets/camera.json5
      SKYSERVO_TIMING: ${SKYSERVO_TIMING:-realtime}
    secrets: [ca.crt, camera.crt, camera.key, camera.json5]
    # devices: ["/dev/video0:/dev/video0"]          # a USB camera; an rtsp:// source needs none
    healthcheck: {<<: *health, test: ["CMD-SHELL", "skyservo health camera --timeout 4"]}

  # --- profile record: every topic of the vehicle into ${SKYSERVO_OUT}/flights/ (docs/recording.md);
  # the recorder role reads and can send nothing. With the sim profile the mission records already.
  recorder:
    <<: *skyservo
    profiles: [record]
    image: localhost/skyservo/mission:latest        # the recording libraries are in the mission image
    command: ["skyservo", "record", "--out", "/out/flights/", "--keep-mb", "${RECORD_KEEP_MB:-20000}"]
    environment: {<<: *environment, ZENOH_CONFIG: /run/secrets/recorder.json5}
    secrets: [ca.crt, recorder.crt, recorder.key, recorder.json5]
    volumes:
      - ./deploy/compose/skyservo.yaml:/etc/skyservo/skyservo.yaml:ro
      - ${SKYSERVO_OUT:-./out/compose}:/out
    stop_signal: SIGTERM                            # the file is finished on the way out:
    stop_grace_period: 60s                          # a deep queue of views takes a while to write

# every file of `skyservo secrets init` a container needs, each mounted only where its role runs
secrets:
  ca.crt: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/ca.crt"}
  passwords.txt: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/passwords.txt"}
  router.crt: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/router.crt"}
  router.key: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/router.key"}
  router.json5: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/router.json5"}
  monitor.crt: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/monitor.crt"}
  monitor.key: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/monitor.key"}
  monitor.json5: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/monitor.json5"}
  sim_bridge.crt: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/sim_bridge.crt"}
  sim_bridge.key: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/sim_bridge.key"}
  sim_bridge.json5: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/sim_bridge.json5"}
  camera.crt: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/camera.crt"}
  camera.key: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/camera.key"}
  camera.json5: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/camera.json5"}
  perception.crt: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/perception.crt"}
  perception.key: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/perception.key"}
  perception.json5: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/perception.json5"}
  control.crt: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/control.crt"}
  control.key: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/control.key"}
  control.json5: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/control.json5"}
  vehicle_io.crt: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/vehicle_io.crt"}
  vehicle_io.key: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/vehicle_io.key"}
  vehicle_io.json5: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/vehicle_io.json5"}
  operator.crt: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/operator.crt"}
  operator.key: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/operator.key"}
  operator.json5: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/operator.json5"}
  recorder.crt: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/recorder.crt"}
  recorder.key: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/recorder.key"}
  recorder.json5: {file: "${SKYSERVO_SECRETS:-./out/compose/secrets}/recorder.json5"}
