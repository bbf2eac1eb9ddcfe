#!/usr/bin/env bash
# Host preparation for podman + podman-compose on a machine with no Docker daemon and no image
# registry (checked on this machine kind; see ../shared/notes/stack-facts.md, "Containers").
# Every step runs only where it is needed, so running this again is harmless:
#   1. podman, podman-compose, debootstrap missing -> apt-get install
#   2. hybrid cgroups with cgroup v2 still holding the hugetlb controller (crun refuses to start
#      containers then) -> mount hugetlb as a v1 hierarchy
#   3. containers.conf with default_ulimits = [] (setting RLIMIT_NPROC/NOFILE is not permitted
#      here): written to $CONTAINERS_CONF, default out/compose/containers.conf; export that
#      variable yourself for later podman commands
#   4. no base image $BASE_IMAGE (default localhost/skyservo-base:bookworm) and no registry ->
#      debootstrap a minimal Debian bookworm with Python 3.11 and import it (~2.5 min)
# Needs root for 1, 2 and 4. On a machine with Docker or a reachable registry none of this is needed:
# build with the default base, python:3.11-slim.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
BASE_IMAGE=${BASE_IMAGE:-localhost/skyservo-base:bookworm}
CONTAINERS_CONF=${CONTAINERS_CONF:-$ROOT/out/compose/containers.conf}
say() { echo "prepare_host: $*"; }

if ! command -v podman >/dev/null || ! command -v podman-compose >/dev/null || ! command -v debootstrap >/dev/null; then
  say "installing podman podman-compose debootstrap"
  # a fresh machine may have no package lists yet: fetch them once if the first try fails
  DEBIAN_FRONTEND=noninteractive apt-get install -y -q podman podman-compose debootstrap >/dev/null \
    || { apt-get update -q >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -q podman podman-compose \
         debootstrap >/dev/null; }
fi

if [ -f /sys/fs/cgroup/unified/cgroup.controllers ] && grep -qw hugetlb /sys/fs/cgroup/unified/cgroup.controllers; then
  say "moving the hugetlb cgroup controller from v2 to v1 (crun refuses hybrid cgroups otherwise)"
  mkdir -p /sys/fs/cgroup/hugetlb
  mount -t cgroup -o hugetlb cgroup /sys/fs/cgroup/hugetlb
fi

if [ ! -f "$CONTAINERS_CONF" ]; then
  say "writing $CONTAINERS_CONF (default_ulimits = [])"
  mkdir -p "$(dirname "$CONTAINERS_CONF")"
  printf '[containers]\ndefault_ulimits = []\n' > "$CONTAINERS_CONF"
fi
export CONTAINERS_CONF

if ! podman image exists "$BASE_IMAGE"; then
  if [ "$BASE_IMAGE" = "python:3.11-slim" ] || [ "$BASE_IMAGE" = "docker.io/library/python:3.11-slim" ]; then
    say "pulling $BASE_IMAGE"; podman pull "$BASE_IMAGE"
  else
    DIR=$(mktemp -d /var/tmp/skyservo-base.XXXXXX)
    say "building the base image $BASE_IMAGE with debootstrap in $DIR (no registry answers here)"
    t0=$(date +%s)
    debootstrap --variant=minbase --include=python3,python3-venv,python3-pip,ca-certificates \
      bookworm "$DIR" http://deb.debian.org/debian >"$DIR.log" 2>&1 || { tail -20 "$DIR.log"; exit 1; }
    rm -rf "$DIR"/var/cache/apt/archives/*.deb "$DIR"/var/lib/apt/lists/*
    tar -C "$DIR" -c . | podman import -q - "$BASE_IMAGE" >/dev/null
    rm -rf "$DIR" "$DIR.log"
    say "base image $BASE_IMAGE ready in $(( $(date +%s) - t0 )) s"
  fi
fi
