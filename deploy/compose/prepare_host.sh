#!/usr/bin/env bash
# Host preparation for make compose-test: a Docker-compatible engine, a compose program and the base
# image, each the best this machine offers (checked on this machine kind; docs/deployment.md):
#   engine:  a Docker daemon that answers > Debian's docker.io, dockerd started here > podman's Docker
#            API (`podman system service`, its socket as DOCKER_HOST)
#   compose: Compose v2 (the docker CLI plugin): built with Go from the Go module proxy when that
#            answers, else Debian's own build of it (trixie's docker-compose 2.x, one Go binary needing
#            only libc) > Debian's docker-compose 1.29 (profiles, service_healthy) > podman-compose
#   base:    $BASE_IMAGE in that engine: from podman's store, a registry, or debootstrap (~2.5 min)
# Every step runs only when its check says so: running this again is harmless. Writes $OUT/host.env
# (COMPOSE, DOCKER_HOST for compose_test.sh) and $OUT/host.json (what was chosen, and every attempt
# that failed with why). Needs root; may add bookworm-backports to apt's sources (Go 1.23, for the
# Go build) and leaves dockerd or podman's API service running.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
OUT=${SKYSERVO_OUT:-$ROOT/out/compose}
BASE_IMAGE=${BASE_IMAGE:-localhost/skyservo-base:bookworm}
CONTAINERS_CONF=${CONTAINERS_CONF:-$OUT/containers.conf}
COMPOSE_MODULE=github.com/docker/compose/v5 COMPOSE_VERSION=v5.8.1   # needs a newer Go than Debian's
PLUGINS=/usr/local/lib/docker/cli-plugins
mkdir -p "$OUT"
say() { echo "prepare_host: $*"; }
tried=()                                    # "what: why" of every attempt that failed
failed() { tried+=("$1"); say "no: $1"; }
apt_install() {  # a fresh machine may have no package lists yet: fetch them once if the first try fails
  DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "$@" >/dev/null 2>&1 \
    || { apt-get update -q >/dev/null 2>&1 && DEBIAN_FRONTEND=noninteractive apt-get install -y -q \
         --no-install-recommends "$@" >/dev/null 2>&1; }
}
engine_up() { timeout 20 docker info >/dev/null 2>&1; }
wait_engine() { for _ in $(seq 60); do engine_up && return 0; sleep 1; done; return 1; }

# crun and runc refuse this VM's hybrid cgroups while cgroup v2 still holds a controller (hugetlb)
if [ -f /sys/fs/cgroup/unified/cgroup.controllers ] && grep -qw hugetlb /sys/fs/cgroup/unified/cgroup.controllers; then
  say "moving the hugetlb cgroup controller from v2 to v1"
  mkdir -p /sys/fs/cgroup/hugetlb && mount -t cgroup -o hugetlb cgroup /sys/fs/cgroup/hugetlb
fi

# --- engine ----------------------------------------------------------------------------------------------
command -v docker >/dev/null || apt_install docker.io || true   # the CLI (this kind ships one in /usr/local/bin)
start_dockerd() {
  unset DOCKER_HOST   # dockerd answers on the default socket
  command -v dockerd >/dev/null || apt_install docker.io || { failed "docker.io: apt-get install failed"; return 1; }
  say "starting dockerd (log $OUT/dockerd.log)"
  # --iptables=false: podman's netavark rules and its FORWARD chain stay as they are; the stack's
  # networks need no NAT (nothing leaves the host) and builds use the host's network
  nohup dockerd --iptables=false --ip-masq=false >"$OUT/dockerd.log" 2>&1 &
  wait_engine || { failed "docker.io: dockerd did not answer in 60 s: $(tail -n 1 "$OUT/dockerd.log")"; return 1; }
}
start_podman_service() {
  command -v podman >/dev/null || apt_install podman || { failed "podman: apt-get install failed"; return 1; }
  [ -f "$CONTAINERS_CONF" ] || printf '[containers]\ndefault_ulimits = []\n' >"$CONTAINERS_CONF"  # no RLIMIT_NPROC here
  export CONTAINERS_CONF DOCKER_HOST=unix:///run/skyservo-podman.sock
  engine_up && return 0   # started by an earlier run
  say "starting podman's Docker API on $DOCKER_HOST (log $OUT/podman-service.log)"
  nohup podman system service --time=0 "$DOCKER_HOST" >"$OUT/podman-service.log" 2>&1 &
  wait_engine || { failed "podman system service: no answer in 60 s: $(tail -n 1 "$OUT/podman-service.log")"; return 1; }
}
to_engine() {  # the base image into engine $1 (docker or podman)
  "$1" image inspect "$BASE_IMAGE" >/dev/null 2>&1 && return 0
  if [ "$1" = docker ] && command -v podman >/dev/null && podman image exists "$BASE_IMAGE"; then
    say "copying $BASE_IMAGE from podman's store"; podman save "$BASE_IMAGE" | docker load -q >/dev/null
  elif [ "${BASE_IMAGE#docker.io/library/}" = "python:3.11-slim" ]; then
    "$1" pull -q "$BASE_IMAGE" >/dev/null
  else
    command -v debootstrap >/dev/null || apt_install debootstrap
    DIR=$(mktemp -d /var/tmp/skyservo-base.XXXXXX)
    say "building the base image $BASE_IMAGE with debootstrap in $DIR (no registry answers here)"
    t0=$(date +%s)
    debootstrap --variant=minbase --include=python3,python3-venv,python3-pip,ca-certificates \
      bookworm "$DIR" http://deb.debian.org/debian >"$DIR.log" 2>&1 || { tail -20 "$DIR.log"; return 1; }
    rm -rf "$DIR"/var/cache/apt/archives/*.deb "$DIR"/var/lib/apt/lists/*
    tar -C "$DIR" -c . | "$1" import -q - "$BASE_IMAGE" >/dev/null
    rm -rf "$DIR" "$DIR.log"
    say "base image $BASE_IMAGE ready in $(( $(date +%s) - t0 )) s"
  fi
}
runs() { timeout 120 docker run --rm "$BASE_IMAGE" true >/dev/null 2>"$OUT/run-probe.log"; }
engine=""
if engine_up || start_dockerd; then
  if to_engine docker && runs; then engine=docker
  else failed "docker.io: a container did not start: $(tail -n 1 "$OUT/run-probe.log" 2>/dev/null)"; fi
fi
if [ -z "$engine" ] && start_podman_service; then
  if to_engine docker && runs; then engine=podman-api
  else failed "podman system service: a container did not start: $(tail -n 1 "$OUT/run-probe.log" 2>/dev/null)"; fi
fi

# --- compose ---------------------------------------------------------------------------------------------
v2() { docker compose version >/dev/null 2>&1; }
go_compose() {  # Compose v2 from the Go module proxy: Debian's Go 1.19 is too old, bookworm-backports has 1.23
  local proxy=${GOPROXY:-https://proxy.golang.org}; proxy=${proxy%%,*}
  # asked before any toolchain is installed: where the proxy does not answer, a no costs seconds
  if ! python3 -c "import sys, urllib.request; urllib.request.urlopen(sys.argv[1], timeout=15)" \
      "$proxy/$COMPOSE_MODULE/@v/list" >/dev/null 2>&1; then
    failed "Compose v2 with Go: the Go module proxy $proxy did not answer"; return 1
  fi
  if ! command -v go >/dev/null && [ ! -x /usr/lib/go-1.23/bin/go ]; then
    printf 'Types: deb\nURIs: http://deb.debian.org/debian\nSuites: bookworm-backports\nComponents: main\nSigned-By: %s\n' \
      /usr/share/keyrings/debian-archive-keyring.gpg >/etc/apt/sources.list.d/debian-backports.sources
    apt-get update -q >/dev/null 2>&1; apt_install -t bookworm-backports golang-1.23-go \
      || { failed "Go: golang-1.23-go from bookworm-backports did not install"; return 1; }
  fi
  local go gobin; go=$(command -v go || echo /usr/lib/go-1.23/bin/go); gobin=$(mktemp -d)
  # the module proxy first, with the machine's own Go: a no there costs seconds, not a toolchain download
  if ! timeout 60 env GOTOOLCHAIN=local "$go" list -m -versions "$COMPOSE_MODULE" >"$gobin/log" 2>&1; then
    failed "Compose v2 with Go: the Go module proxy did not answer ($(tail -n 1 "$gobin/log"))"; return 1
  fi
  say "building $COMPOSE_MODULE@$COMPOSE_VERSION with Go (GOTOOLCHAIN=go1.27.3)"
  GOTOOLCHAIN=go1.27.3 GOBIN=$gobin timeout 1800 "$go" install -trimpath \
    -ldflags "-s -w -X $COMPOSE_MODULE/internal.Version=$COMPOSE_VERSION" "$COMPOSE_MODULE/cmd@$COMPOSE_VERSION" \
    >"$OUT/go-compose.log" 2>&1 || { failed "Compose v2 with Go: go install failed: $(tail -n 1 "$OUT/go-compose.log")"; return 1; }
  install -D -m 0755 "$gobin/cmd" "$PLUGINS/docker-compose"
}
debian_compose() {  # trixie's docker-compose .deb through a private apt list: the host's sources stay bookworm's
  local d; d=$(mktemp -d)
  mkdir -p "$d/lists/partial" "$d/cache/archives/partial"
  printf 'Types: deb\nURIs: http://deb.debian.org/debian\nSuites: trixie\nComponents: main\nSigned-By: %s\n' \
    /usr/share/keyrings/debian-archive-keyring.gpg >"$d/trixie.sources"
  local o=(-o "Dir::Etc::sourcelist=$d/trixie.sources" -o Dir::Etc::sourceparts=- -o "Dir::State::Lists=$d/lists"
           -o "Dir::Cache=$d/cache")
  say "installing Debian trixie's docker-compose (Compose v2)"
  (cd "$d" && apt-get "${o[@]}" update -q && apt-get "${o[@]}" download docker-compose) >"$d/log" 2>&1 \
    && dpkg -i "$d"/docker-compose_2.*.deb >>"$d/log" 2>&1 \
    || { failed "Debian trixie's docker-compose: $(tail -n 1 "$d/log")"; return 1; }
}
compose=""
if [ -n "$engine" ]; then
  v2 || go_compose || true
  v2 || debian_compose || true
  if v2; then compose="docker compose"
  elif command -v docker-compose >/dev/null || apt_install docker-compose; then compose=docker-compose
  else failed "docker-compose 1.29: apt-get install failed"; fi
fi
if [ -z "$compose" ]; then  # the last resort: podman itself, no Docker API
  engine=podman; compose=podman-compose
  command -v podman-compose >/dev/null || apt_install podman podman-compose
  [ -f "$CONTAINERS_CONF" ] || printf '[containers]\ndefault_ulimits = []\n' >"$CONTAINERS_CONF"
  export CONTAINERS_CONF
  unset DOCKER_HOST; to_engine podman
fi

say "compose: $compose, engine: $engine${DOCKER_HOST:+ at $DOCKER_HOST}"
printf 'COMPOSE="%s"\nENGINE=%s\nDOCKER_HOST=%s\nCONTAINERS_CONF=%s\n' "$compose" "$engine" "${DOCKER_HOST:-}" \
  "$CONTAINERS_CONF" >"$OUT/host.env"
python3 - "$OUT/host.json" "$compose" "$engine" "${tried[@]+"${tried[@]}"}" <<'PYEOF'
import json, sys, time
path, compose, engine, *tried = sys.argv[1:]
try:  # what failed in earlier preparations of this machine stays on record
    old = json.load(open(path))
    before = old.get("tried_before", []) + old.get("tried", [])
except (OSError, ValueError):
    before = []
json.dump({"compose": compose, "engine": engine, "prepared": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "tried": tried, "tried_before": sorted(set(before) - set(tried))}, open(path, "w"), indent=2)
PYEOF
