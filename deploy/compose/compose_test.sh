#!/usr/bin/env bash
# make compose-test: build the images from the working tree with compose, bring the `sim` profile of
# docker-compose.yml up as a user would (`compose up -d`: the mission starts only once every service's
# healthcheck passes, depends_on service_healthy), judge the flight from trajectory.csv, bring
# everything down. Secure: credentials from `skyservo secrets init` (out/compose/secrets), and a rogue
# container with the camera's identity attacks during the flight: the judge wants 0 messages injected
# (and 0 lost). Checks that every image and container runs as a non-root user and that compose waited
# for health. Prints the compose program and engine, build time, image sizes and the flight's summary
# line; out/compose/ keeps result.json (with compose, compose_version, engine, engine_version,
# compose_tried), trajectory.csv, trajectory.png, scene.yaml and every container's log.
#
# Compose v2 on a Docker engine is the aim; deploy/compose/prepare_host.sh finds or installs the best
# there is (and records what failed) only when a check below says it is needed. podman-compose, the
# last resort, knows no profiles and no service_healthy: then the services are named and the mission
# waits for their liveliness tokens itself.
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
# the router's published port (nothing here uses it): a free one, so that another stack on this host
# holding 7447 cannot make this one fail
export ROUTER_PORT=${ROUTER_PORT:-$("$PY" -c 'import socket; s = socket.socket(); s.bind(("", 0)); print(s.getsockname()[1])')}
say() { echo "compose-test: $*"; }
mkdir -p "$OUT"

# --- host: engine, compose, base image (prepare_host.sh only when a check fails) -----------------------
if [ -z "${BASE_IMAGE:-}" ]; then
  BASE_IMAGE=localhost/skyservo-base:bookworm
  timeout 20 docker image inspect docker.io/library/python:3.11-slim >/dev/null 2>&1 \
    && BASE_IMAGE=docker.io/library/python:3.11-slim
fi
export BASE_IMAGE
ready() {
  [ -f "$OUT/host.env" ] || return 1
  . "$OUT/host.env"
  if [ -n "$DOCKER_HOST" ]; then export DOCKER_HOST; else unset DOCKER_HOST; fi
  export CONTAINERS_CONF
  CLI=docker; [ "$ENGINE" = podman ] && CLI=podman
  timeout 20 $CLI info >/dev/null 2>&1 && $COMPOSE version >/dev/null 2>&1 \
    && $CLI image inspect "$BASE_IMAGE" >/dev/null 2>&1
}
if ! ready; then
  say "host preparation needed (no engine, compose or base image $BASE_IMAGE that answers)"
  bash deploy/compose/prepare_host.sh
  ready || { say "FAILED: the host preparation left no engine, compose or base image that works"; exit 1; }
fi
if [ "$CLI" = podman ]; then
  engine="Podman $(podman version --format '{{.Server.Version}}' 2>/dev/null || podman version --format '{{.Version}}')"
else
  engine=$(docker version --format '{{range .Server.Components}}{{if or (eq .Name "Engine") (eq .Name "Podman Engine")}}{{.Name}} {{.Version}}{{end}}{{end}}')
  engine=${engine/#Engine/Docker Engine}
fi
compose_version=$($COMPOSE version --short 2>/dev/null || $COMPOSE version | head -n 1)
say "compose: $COMPOSE $compose_version; engine: $engine${DOCKER_HOST:+ at $DOCKER_HOST}"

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
TARGETS=(router control vehicle_io perception sim mission)
mkdir -p "$OUT/logs"
t_build=$(date +%s)
if [ "$COMPOSE" = podman-compose ]; then
  export BUILDAH_ISOLATION=${BUILDAH_ISOLATION:-chroot}
  for t in "${TARGETS[@]}"; do
    podman build -q --network host -f deploy/docker/Dockerfile --build-arg BASE_IMAGE="$BASE_IMAGE" \
      --target "$t" -t "localhost/skyservo/$t:latest" . >/dev/null
  done
else  # the images of the active profiles (.env: sim), built as `compose build` builds them
  $COMPOSE build >"$OUT/logs/compose-build.log" 2>&1 || { tail -30 "$OUT/logs/compose-build.log"; exit 1; }
fi
build_s=$(( $(date +%s) - t_build ))
say "built ${TARGETS[*]} in $build_s s"

# --- credentials: every container gets only its own role's files (compose secrets) -------------------
# Re-running keeps the keys and passwords (secrets init never overwrites them without --force)
SECRETS=${SKYSERVO_SECRETS:-$OUT/secrets}
mkdir -p "$SECRETS"
SECRETS=$(cd "$SECRETS" && pwd)   # podman-compose passes a secret's file to podman as it is: absolute
export SKYSERVO_SECRETS=$SECRETS
"$PY" -m deploy.cli secrets init "$SECRETS" --endpoint tls/router:7447 --listen tls/0.0.0.0:7447 \
  --installed-at /run/secrets --san localhost --vehicle "${SKYSERVO_VEHICLE:-uav1}" >"$OUT/secrets.log"
# the containers' user must read its keys (file secrets keep the host's owner and mode 0600) and
# write the flight's files into out/
USER_ID=${SKYSERVO_UID:-10001}:${SKYSERVO_GID:-10001}
chown -R "$USER_ID" "$SECRETS" && chown "$USER_ID" "$OUT"
say "credentials in $SECRETS (mutual TLS, passwords, default-deny ACL; see secrets.log), owned by $USER_ID"

# --- every image's own user (no compose `user:`) is not root ---------------------------------------------
users="" bad=""
for t in "${TARGETS[@]}"; do
  u=$($CLI run --rm --entrypoint id "localhost/skyservo/$t:latest" -u 2>&1) || u="?"
  users+=" $t:$u"; [[ "$u" =~ ^[1-9][0-9]*$ ]] || bad+=" $t:$u"
done
[ -z "$bad" ] || { say "FAILED: images that run as root or as no known user:$bad"; exit 1; }
say "image users:$users"

# --- fly --------------------------------------------------------------------------------------------
SIM_SERVICES=(router perception control sim_bridge vehicle_io)
C=($COMPOSE -p "$COMPOSE_PROJECT_NAME" -f docker-compose.yml)
cid() {  # a service's container
  if [ "$COMPOSE" = podman-compose ]; then echo "${COMPOSE_PROJECT_NAME}_$1_1"; else "${C[@]}" ps -a -q "$1"; fi
}
down() {
  [ -z "${events:-}" ] || kill "$events" 2>/dev/null || true
  for s in "${SIM_SERVICES[@]}"; do $CLI logs "$(cid "$s")" >"$OUT/logs/$s.log" 2>&1 || true; done
  "${C[@]}" down -t 10 >"$OUT/logs/compose-down.log" 2>&1 || true
}
rm -f "$OUT"/result.json "$OUT"/trajectory.csv "$OUT"/trajectory.png "$OUT"/scene.yaml "$OUT"/flight*.mcap
"${C[@]}" down -t 5 >/dev/null 2>&1 || true   # a stack left over from an interrupted run
[ "${KEEP_UP:-0}" = 1 ] || trap down EXIT
t_fly=$(date +%s)
events=""
if [ "$COMPOSE" != podman-compose ]; then  # when each container turned healthy and the mission started
  $CLI events --filter type=container --filter "label=com.docker.compose.project=$COMPOSE_PROJECT_NAME" \
    --filter event=start --filter event=health_status --format '{{json .}}' >"$OUT/logs/events.jsonl" 2>&1 &
  events=$!
fi
if [ "$COMPOSE" = podman-compose ]; then
  # no profiles, no service_healthy: name the sim profile's services; the mission polls their tokens
  export MISSION_WAIT=120
  "${C[@]}" up -d "${SIM_SERVICES[@]}" >"$OUT/logs/compose-up.log" 2>&1 || { tail -20 "$OUT/logs/compose-up.log"; exit 1; }
  MISSION=${COMPOSE_PROJECT_NAME}_mission_run
  podman rm -f "$MISSION" >/dev/null 2>&1 || true
  "${C[@]}" run --no-deps -d --name "$MISSION" mission >"$OUT/logs/compose-run.log" 2>&1 \
    || { tail -20 "$OUT/logs/compose-run.log"; exit 1; }
else
  # as a user runs it: the profile from .env; up returns once the mission has started, which compose
  # does only after every service it depends on reported healthy. Bounded: an engine that never runs
  # the healthchecks (podman's API without systemd timers) leaves them `starting` for ever
  timeout "${UP_TIMEOUT:-600}" "${C[@]}" up -d >"$OUT/logs/compose-up.log" 2>&1 \
    || { rc=$?; tail -20 "$OUT/logs/compose-up.log"; say "FAILED: compose up (exit $rc)"; exit 1; }
  MISSION=$(cid mission)
fi
say "stack up in $(( $(date +%s) - t_fly )) s (project $COMPOSE_PROJECT_NAME, scene $SKYSERVO_SCENE, timing ${SKYSERVO_TIMING:-lockstep})"
# a rogue container on the stack's network with a valid but unprivileged identity (the camera's)
# tries to fly the vehicle during the flight: nothing it sends may reach a service
ROGUE=${COMPOSE_PROJECT_NAME}_rogue
$CLI rm -f "$ROGUE" >/dev/null 2>&1 || true
rogue_mounts=()
for f in ca.crt camera.crt camera.key camera.json5; do rogue_mounts+=(-v "$SECRETS/$f:/run/secrets/$f:ro"); done
$CLI run -d --name "$ROGUE" --network "${COMPOSE_PROJECT_NAME}_default" "${rogue_mounts[@]}" \
  -e SKYSERVO_VEHICLE="${SKYSERVO_VEHICLE:-uav1}" localhost/skyservo/mission:latest \
  python -m deploy.security.attack --zenoh-config /run/secrets/camera.json5 --rate 100 >/dev/null
$CLI logs -f "$MISSION" 2>&1 | tee "$OUT/logs/mission.log"
mission_rc=$($CLI wait "$MISSION")
$CLI wait "$ROGUE" >/dev/null 2>&1 || true
$CLI logs "$ROGUE" >"$OUT/logs/rogue.log" 2>&1 || true
$CLI rm -f "$ROGUE" >/dev/null 2>&1 || true
say "rogue container (camera identity): $(tail -n 1 "$OUT/logs/rogue.log")"
fly_s=$(( $(date +%s) - t_fly ))

# --- the stack as compose ran it: users, health, and that the mission waited for it --------------------
ids=(); for s in "${SIM_SERVICES[@]}" mission; do ids+=("$(cid "$s")"); done
if [ "$CLI" = podman ]; then  # podman runs healthchecks from systemd timers, absent here: once by hand
  for s in "${SIM_SERVICES[@]}"; do podman healthcheck run "$(cid "$s")" >/dev/null 2>&1 || true; done
fi
$CLI inspect "${ids[@]}" >"$OUT/logs/inspect.json"
[ -z "$events" ] || kill "$events" 2>/dev/null || true
for s in "${SIM_SERVICES[@]}"; do $CLI exec "$(cid "$s")" id -u >"$OUT/logs/$s.uid" 2>&1 || true; done
set +e
stack=$("$PY" - "$OUT" "$COMPOSE" "$compose_version" "$engine" "${SIM_SERVICES[@]}" <<'PYEOF'
import json, sys
from pathlib import Path
out, compose, compose_version, engine, *services = sys.argv[1:]
out = Path(out)
by = dict(zip(services + ["mission"], json.loads((out / "logs/inspect.json").read_text())))
uids = {s: (out / f"logs/{s}.uid").read_text().strip() for s in services}
health = {s: by[s]["State"].get("Health") or by[s]["State"].get("Healthcheck") or {} for s in services}
status = {s: h.get("Status", "none") for s, h in health.items()}
# compose waited when every service had turned healthy before the mission's container started (from the
# engine's events, streamed during the flight: State.Health keeps only the last 5 checks)
events = [json.loads(line) for line in (out / "logs/events.jsonl").read_text().splitlines()
          if line.startswith("{")] if (out / "logs/events.jsonl").exists() else []
def first(status, cid):
    return min((e["timeNano"] for e in events if e.get("status") == status and e.get("id") == cid), default=None)
started = first("start", by["mission"]["Id"])
healthy = {s: first("health_status: healthy", by[s]["Id"]) for s in services}
waited = started is not None and all(v is not None and v <= started for v in healthy.values())
host = json.loads((out / "host.json").read_text()) if (out / "host.json").exists() else {}
rec = {"compose": compose, "compose_version": compose_version, "engine": engine.rsplit(" ", 1)[0],
       "engine_version": engine.rsplit(" ", 1)[-1], "compose_tried": host.get("tried", []) + host.get("tried_before", []),
       "compose_waited_for_health": waited, "health_after_flight": status,
       "container_uids": uids, "mission_uid": by["mission"]["Config"].get("User", "")}
res = out / "result.json"
if res.exists():
    r = json.loads(res.read_text()); r.update(rec); res.write_text(json.dumps(r, indent=2) + "\n")
for s, h in health.items():
    if status[s] != "healthy" and h.get("Log"):
        print(f"  {s} {status[s]}: last check exit {h['Log'][-1]['ExitCode']}: {h['Log'][-1]['Output'].strip()[-200:]}")
root = [s for s, u in uids.items() if u in ("0", "") or not u.isdigit()]
print(f"healthchecks after the flight: {' '.join(f'{s}:{v}' for s, v in status.items())}; container uids: "
      f"{' '.join(f'{s}:{u}' for s, u in uids.items())}; compose waited for health before the mission: {waited}")
ok = not root and (waited or compose == "podman-compose")
sys.exit(0 if ok else 1)
PYEOF
)
stack_rc=$?
set -e
say "$stack"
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
$CLI images --format '  {{.Repository}}:{{.Tag}} {{.Size}}' | grep -E 'skyservo(/|-base)' | sort
[ "$mission_rc" = 0 ] && [ "$judged_rc" = 0 ] && [ "$stack_rc" = 0 ]
