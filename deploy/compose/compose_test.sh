#!/usr/bin/env bash
# make compose-test: build the images from the working tree, bring the `sim` profile of
# docker-compose.yml up with podman-compose, fly the scene (default scenes/default.yaml) with the
# one-shot mission container, judge the flight from trajectory.csv, bring everything down. Secure:
# credentials from `skyservo secrets init` (out/compose/secrets), and a rogue container with the
# camera's identity attacks during the flight: the judge wants 0 messages injected (and 0 lost).
# Prints build time, image sizes and the flight's summary line; out/compose/ keeps result.json,
# trajectory.csv, trajectory.png, scene.yaml and every container's log.
#
# Host preparation (podman, cgroups, containers.conf, a base image where no registry answers) is in
# deploy/compose/prepare_host.sh and runs only when one of its checks says it is needed.
# Environment: BASE_IMAGE (default python:3.11-slim when present, else the debootstrap base),
# SKYSERVO_SCENE (a file name in scenes/, default default.yaml), SKYSERVO_TIMING (lockstep),
# MISSION_TIMEOUT (900 s), KEEP_UP=1 (leave the stack running).
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
cd "$ROOT"
OUT=${SKYSERVO_OUT:-$ROOT/out/compose}
export SKYSERVO_OUT=$OUT SKYSERVO_SCENE=${SKYSERVO_SCENE:-default.yaml}
export COMPOSE_PROJECT_NAME=${COMPOSE_PROJECT_NAME:-skyservo}
PY=${PYTHON:-python3}
say() { echo "compose-test: $*"; }
mkdir -p "$OUT"

# --- host preparation, only where needed ----------------------------------------------------------
export CONTAINERS_CONF=${CONTAINERS_CONF:-$OUT/containers.conf}
need=()
command -v podman >/dev/null && command -v podman-compose >/dev/null || need+=("podman")
[ -f /sys/fs/cgroup/unified/cgroup.controllers ] && grep -qw hugetlb /sys/fs/cgroup/unified/cgroup.controllers \
  && need+=("hugetlb cgroup")
[ -f "$CONTAINERS_CONF" ] || need+=("containers.conf")
if [ -z "${BASE_IMAGE:-}" ]; then
  if command -v podman >/dev/null && podman image exists docker.io/library/python:3.11-slim; then
    BASE_IMAGE=docker.io/library/python:3.11-slim
  else
    BASE_IMAGE=localhost/skyservo-base:bookworm
  fi
fi
export BASE_IMAGE
command -v podman >/dev/null && podman image exists "$BASE_IMAGE" || need+=("base image $BASE_IMAGE")
if [ ${#need[@]} -gt 0 ]; then
  say "host preparation needed: ${need[*]}"
  bash deploy/compose/prepare_host.sh
fi

# pip inside the build: this machine's TLS proxy needs its CA bundle (pip's own certifi fails)
CA=deploy/docker/certs/ca.crt
if [ ! -f "$CA" ] && "$PY" - <<'PYEOF'
import glob, io, os, ssl, sys, urllib.request, zipfile, ensurepip
index = os.environ.get("PIP_INDEX_URL", "https://pypi.org/simple/")
whl = glob.glob(os.path.join(os.path.dirname(ensurepip.__file__), "_bundled", "pip-*.whl"))
if not whl:
    sys.exit(1)
pem = zipfile.ZipFile(whl[0]).read("pip/_vendor/certifi/cacert.pem").decode()
try:  # what the image's own pip trusts
    urllib.request.urlopen(index, context=ssl.create_default_context(cadata=pem), timeout=15)
    sys.exit(1)  # reachable: no extra CA
except Exception:
    urllib.request.urlopen(index, context=ssl.create_default_context(cafile="/etc/ssl/certs/ca-certificates.crt"),
                           timeout=15)
    sys.exit(0)  # reachable only with the host's bundle
PYEOF
then
  say "pip needs this host's CA bundle inside the build: copying it to $CA (git-ignored, build stages only)"
  cp /etc/ssl/certs/ca-certificates.crt "$CA"
fi

# --- build ------------------------------------------------------------------------------------------
export BUILDAH_ISOLATION=${BUILDAH_ISOLATION:-chroot}
TARGETS=(router control vehicle_io perception sim mission)
t_build=$(date +%s)
for t in "${TARGETS[@]}"; do
  s=$(date +%s)
  podman build -q --network host -f deploy/docker/Dockerfile --build-arg BASE_IMAGE="$BASE_IMAGE" \
    --target "$t" -t "localhost/skyservo/$t:latest" . >/dev/null
  say "built localhost/skyservo/$t in $(( $(date +%s) - s )) s"
done
build_s=$(( $(date +%s) - t_build ))

# --- credentials: every container gets only its own role's files (compose secrets) -------------------
# Re-running keeps the keys and passwords (secrets init never overwrites them without --force)
SECRETS=${SKYSERVO_SECRETS:-$OUT/secrets}
mkdir -p "$SECRETS"
SECRETS=$(cd "$SECRETS" && pwd)   # podman-compose passes a secret's file to podman as it is: absolute
export SKYSERVO_SECRETS=$SECRETS
"$PY" -m deploy.cli secrets init "$SECRETS" --endpoint tls/router:7447 --listen tls/0.0.0.0:7447 \
  --installed-at /run/secrets --san localhost --vehicle "${SKYSERVO_VEHICLE:-uav1}" >"$OUT/secrets.log"
say "credentials in $SECRETS (mutual TLS, passwords, default-deny ACL; see secrets.log)"

# --- fly --------------------------------------------------------------------------------------------
# podman-compose 1.0.3 has no profiles and does not wait for service_healthy: name the services of
# the sim profile; the mission waits for every service's liveliness token itself
SIM_SERVICES=(router perception control sim_bridge vehicle_io)
PC=(podman-compose -p "$COMPOSE_PROJECT_NAME" -f docker-compose.yml)
down() {
  for s in "${SIM_SERVICES[@]}"; do
    podman logs "${COMPOSE_PROJECT_NAME}_${s}_1" >"$OUT/logs/$s.log" 2>&1 || true
  done
  "${PC[@]}" down -t 10 >"$OUT/logs/compose-down.log" 2>&1 || true
}
rm -f "$OUT"/result.json "$OUT"/trajectory.csv "$OUT"/trajectory.png "$OUT"/scene.yaml "$OUT"/flight*.mcap
mkdir -p "$OUT/logs"
"${PC[@]}" down -t 5 >/dev/null 2>&1 || true   # a stack left over from an interrupted run
[ "${KEEP_UP:-0}" = 1 ] || trap down EXIT
t_fly=$(date +%s)
"${PC[@]}" up -d "${SIM_SERVICES[@]}" >"$OUT/logs/compose-up.log" 2>&1 || { tail -20 "$OUT/logs/compose-up.log"; exit 1; }
say "stack up: ${SIM_SERVICES[*]} (project $COMPOSE_PROJECT_NAME, scene $SKYSERVO_SCENE, timing ${SKYSERVO_TIMING:-lockstep})"
# the one-shot mission: its container's exit code is the verdict (podman-compose run does not pass it on)
MISSION=${COMPOSE_PROJECT_NAME}_mission_run
podman rm -f "$MISSION" >/dev/null 2>&1 || true
"${PC[@]}" run --no-deps -d --name "$MISSION" mission >"$OUT/logs/compose-run.log" 2>&1 \
  || { tail -20 "$OUT/logs/compose-run.log"; exit 1; }
# a rogue container on the stack's network with a valid but unprivileged identity (the camera's)
# tries to fly the vehicle during the flight: nothing it sends may reach a service
ROGUE=${COMPOSE_PROJECT_NAME}_rogue
podman rm -f "$ROGUE" >/dev/null 2>&1 || true
rogue_mounts=()
for f in ca.crt camera.crt camera.key camera.json5; do rogue_mounts+=(-v "$SECRETS/$f:/run/secrets/$f:ro"); done
podman run -d --name "$ROGUE" --network "${COMPOSE_PROJECT_NAME}_default" "${rogue_mounts[@]}" \
  -e SKYSERVO_VEHICLE="${SKYSERVO_VEHICLE:-uav1}" localhost/skyservo/mission:latest \
  python -m deploy.security.attack --zenoh-config /run/secrets/camera.json5 --rate 100 >/dev/null
podman logs -f "$MISSION" 2>&1 | tee "$OUT/logs/mission.log"
mission_rc=$(podman wait "$MISSION")
podman rm -f "$MISSION" >/dev/null 2>&1 || true
podman wait "$ROGUE" >/dev/null 2>&1 || true
podman logs "$ROGUE" >"$OUT/logs/rogue.log" 2>&1 || true
podman rm -f "$ROGUE" >/dev/null 2>&1 || true
say "rogue container (camera identity): $(tail -n 1 "$OUT/logs/rogue.log")"
fly_s=$(( $(date +%s) - t_fly ))
# every container's healthcheck, once, by hand (podman runs them from systemd timers, absent here)
health=""
for s in "${SIM_SERVICES[@]}"; do
  if podman healthcheck run "${COMPOSE_PROJECT_NAME}_${s}_1" >/dev/null 2>&1; then health+=" $s:healthy"; else health+=" $s:UNHEALTHY"; fi
done
say "healthchecks:$health"

# --- judge from the files ---------------------------------------------------------------------------
set +e
verdict=$("$PY" - "$OUT" "scenes/$SKYSERVO_SCENE" "$OUT/logs/rogue.log" <<'PYEOF'
import csv, json, math, sys
from pathlib import Path
import yaml
out, scene = Path(sys.argv[1]), yaml.safe_load(open(sys.argv[2]))
rogue = Path(sys.argv[3]).read_text() if Path(sys.argv[3]).exists() else ""
goal, radius = scene["goal"]["position"], float(scene["goal"]["radius"])
try:
    rows = list(csv.DictReader(open(out / "trajectory.csv")))
    res = json.loads((out / "result.json").read_text())
except OSError as e:
    print(f"FAILED: {e}"); sys.exit(1)
last = [float(rows[-1][k]) for k in "xyz"]
d = math.dist(last, goal)
ok = d <= radius and not res.get("collided", True) and bool(res.get("success"))
traffic = res.get("mission", {}).get("traffic", {"injected": ["no traffic check"], "lost": []})
attacked = "attack: sent 1000 command, 1000 setpoint, 100 goal, 100 vehicle_request" in rogue
ok = ok and attacked and not traffic["injected"] and not traffic["lost"]
print(f"{'reached the goal' if ok else 'FAILED'}: last of {len(rows)} trajectory points {d:.2f} m from the goal "
      f"(radius {radius:g} m), collided {res.get('collided')}, min distance {res.get('min_dist_m')} m; "
      f"rogue {'sent 2200 messages' if attacked else 'did not run'}: injected {traffic['injected'] or 0}, "
      f"lost {traffic['lost'] or 0}")
sys.exit(0 if ok else 1)
PYEOF
)
judged_rc=$?
# the mission recorded the flight (--record /out/flight.mcap): the file must read, with the result in it
recorded=$("$PY" -m deploy.cli replay "$OUT/flight.mcap" --summary 2>&1)
recorded_rc=$?
echo "$recorded" >"$OUT/logs/flight_summary.txt"
if [ $recorded_rc = 0 ] && grep -q "result: success" <<<"$recorded"; then
  say "recorded: $(head -n 1 <<<"$recorded") (summary in logs/flight_summary.txt)"
else
  say "FAILED: no readable flight.mcap with the result: $(tail -n 1 <<<"$recorded")"; judged_rc=1
fi
set -e
say "$verdict"
say "build ${build_s} s, flight (up + mission) ${fly_s} s, mission exit ${mission_rc}"
say "image sizes:"
podman images --format '  {{.Repository}}:{{.Tag}} {{.Size}}' | grep -E 'skyservo(/|-base)' | sort
[ "$mission_rc" = 0 ] && [ "$judged_rc" = 0 ]
