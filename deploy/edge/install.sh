#!/usr/bin/env bash
# Install skyservo on an edge companion computer (Debian / Ubuntu / JetPack / Raspberry Pi OS,
# systemd, Python 3.11): a `skyservo` system user, a venv in PREFIX (/opt/skyservo) holding the
# package with only the edge extras, the config in /etc/skyservo (kept if present), the systemd
# units, and skyservo.target enabled. Safe to run again: it skips what is already there and
# upgrades the package in place.
#
#   sudo deploy/edge/install.sh                # from a checkout of the repository
#   deploy/edge/install.sh --dry-run           # print every step, change nothing (no root needed)
#
# Options:
#   --prefix DIR      venv and shared files (default /opt/skyservo; the units are rewritten to it)
#   --etc DIR         config folder (default /etc/skyservo)
#   --unit-dir DIR    where the units go (default /etc/systemd/system)
#   --src DIR         the skyservo source to install (default: this checkout)
#   --python EXE      the Python 3.11 to make the venv with (default python3.11, else python3)
#   --extras LIST     pip extras (default perception,camera,secrets: OpenCV + ONNX Runtime, and cryptography
#                     for `skyservo secrets init`; the base holds common, control and vehicle_io).
#                     Jetson with JetPack's GStreamer OpenCV: see docs/vehicle.md.
#   --secrets DIR     a folder made elsewhere by `skyservo secrets init DIR --installed-at /etc/skyservo/secrets`
#                     (the ground station's CA): copied to ETC/secrets without ca.key. Without it, secrets
#                     are made here when ETC/secrets has none (tls/127.0.0.1:7447, loopback only).
#   --system-site-packages   make the venv see the system's packages (JetPack's python3-opencv)
#   --record          also record every flight: the recording extra and skyservo-recorder.service
#                     (/var/lib/skyservo/flights/, oldest deleted past 20 GB), enabled with the target
#   --no-start        enable the target but do not start it now
#   --dry-run         print the steps instead of running them
set -euo pipefail

PREFIX=/opt/skyservo
ETC=/etc/skyservo
UNIT_DIR=/etc/systemd/system
SRC="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
PYTHON=""
EXTRAS=perception,camera,secrets
SECRETS_FROM=""
VENV_ARGS=()
START=1
RECORD=0
DRY=0
USER_NAME=skyservo

usage() { sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; }

while [[ $# -gt 0 ]]; do
  case "$1" in
    --prefix) PREFIX="${2:?--prefix needs a folder}"; shift 2 ;;
    --etc) ETC="${2:?--etc needs a folder}"; shift 2 ;;
    --unit-dir) UNIT_DIR="${2:?--unit-dir needs a folder}"; shift 2 ;;
    --src) SRC="${2:?--src needs a folder}"; shift 2 ;;
    --python) PYTHON="${2:?--python needs an executable}"; shift 2 ;;
    --extras) EXTRAS="${2?--extras needs a list}"; shift 2 ;;
    --system-site-packages) VENV_ARGS+=(--system-site-packages); shift ;;
    --secrets) SECRETS_FROM="${2:?--secrets needs a folder}"; shift 2 ;;
    --record) RECORD=1; shift ;;
    --no-start) START=0; shift ;;
    --dry-run) DRY=1; shift ;;
    -h|--help) usage; exit 0 ;;
    *) echo "install.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done

EDGE="$SRC/deploy/edge"
SHARE="$PREFIX/share/skyservo"
UNITS=(skyservo-router.service skyservo-camera.service skyservo-perception.service
       skyservo-control.service skyservo-vehicle-io.service skyservo.target)
ENABLE=("${UNITS[@]:0:5}")
if [[ $RECORD -eq 1 ]]; then
  EXTRAS="${EXTRAS:+$EXTRAS,}recording"
  UNITS+=(skyservo-recorder.service)
  ENABLE+=(skyservo-recorder.service)
fi

# run CMD...: print it, and run it unless --dry-run
run() {
  printf '+'; printf ' %q' "$@"; printf '\n'
  if [[ $DRY -eq 0 ]]; then "$@"; fi
}
note() { echo "install.sh: $*"; }

[[ -f "$EDGE/skyservo.yaml" && -f "$SRC/pyproject.toml" ]] || {
  echo "install.sh: --src $SRC is not a skyservo checkout (no pyproject.toml, deploy/edge/skyservo.yaml)" >&2; exit 2; }
if [[ $DRY -eq 0 && $EUID -ne 0 ]]; then
  echo "install.sh: run it as root (sudo), or with --dry-run to see the steps" >&2; exit 1
fi
if [[ -z "$PYTHON" ]]; then
  PYTHON="$(command -v python3.11 || command -v python3 || true)"
fi
[[ -n "$PYTHON" ]] || { echo "install.sh: no python3.11 or python3 found (--python EXE)" >&2; exit 2; }
PYVER="$("$PYTHON" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
[[ "$PYVER" == 3.11 ]] || note "WARNING: $PYTHON is Python $PYVER; skyservo wants 3.11"

note "source $SRC -> venv $PREFIX (extras: ${EXTRAS:-none}), config $ETC, units $UNIT_DIR$([[ $DRY -eq 1 ]] && echo ', DRY RUN')"

# 1. the system user (no login, no home of its own); serial and camera groups where they exist
if id -u "$USER_NAME" >/dev/null 2>&1; then
  note "user $USER_NAME exists"
else
  run useradd --system --user-group --no-create-home --home-dir /var/lib/skyservo --shell /usr/sbin/nologin "$USER_NAME"
fi
for g in dialout video; do
  if getent group "$g" >/dev/null 2>&1; then run usermod -aG "$g" "$USER_NAME"; fi
done

# 2. the venv, and the package with only the edge extras: perception (OpenCV + ONNX Runtime) and
# camera (OpenCV's capture) on top of the base (common, control, vehicle_io: no torch, no pybullet).
if [[ -x "$PREFIX/bin/python" ]]; then
  note "venv $PREFIX exists"
else
  run "$PYTHON" -m venv "${VENV_ARGS[@]}" "$PREFIX"
fi
run "$PREFIX/bin/python" -m pip install --quiet --upgrade pip
CONSTRAINTS=()
if [[ -f "$SRC/constraints.txt" ]]; then CONSTRAINTS=(-c "$SRC/constraints.txt"); fi
SPEC="$SRC"
if [[ -n "$EXTRAS" ]]; then SPEC="$SRC[$EXTRAS]"; fi
run "$PREFIX/bin/python" -m pip install --quiet "${CONSTRAINTS[@]}" "$SPEC"

# 3. shared files: the exported network, the example calibration, the README and the manual (docs/)
run install -d -m 0755 "$SHARE/models" "$SHARE/calibration" "$SHARE/docs"
for f in "$SRC"/models/*.onnx; do
  if [[ -e "$f" ]]; then run install -m 0644 "$f" "$SHARE/models/"; fi
done
run install -m 0644 "$SRC/services/vehicle_io/calibration/sim_320x240.yaml" "$SHARE/calibration/"
run install -m 0644 "$SRC/README.md" "$SHARE/README.md"
for f in "$SRC"/docs/*.md; do run install -m 0644 "$f" "$SHARE/docs/"; done

# 4. config: copied only when absent (yours is never overwritten); readable by the service user only
run install -d -m 0750 -o root -g "$USER_NAME" "$ETC"
for f in skyservo.yaml skyservo.env; do
  if [[ -e "$ETC/$f" ]]; then
    note "$ETC/$f exists: kept (the shipped one is $EDGE/$f)"
  else
    run install -m 0640 -o root -g "$USER_NAME" "$EDGE/$f" "$ETC/$f"
    if [[ "$PREFIX" != /opt/skyservo || "$ETC" != /etc/skyservo ]]; then
      run sed -i -e "s|/opt/skyservo|$PREFIX|g" -e "s|/etc/skyservo|$ETC|g" "$ETC/$f"
    fi
  fi
done
if [[ -e "$ETC/camera.yaml" ]]; then
  note "$ETC/camera.yaml exists: kept"
else
  run install -m 0640 -o root -g "$USER_NAME" "$SRC/services/vehicle_io/calibration/sim_320x240.yaml" "$ETC/camera.yaml"
  note "WARNING: $ETC/camera.yaml is the SIMULATOR's camera: replace it with your camera's calibration before flying"
fi
# 4b. credentials: every process's certificate, key, password and Zenoh config, readable by the
# service user only; the CA's key is never readable by it (and not copied at all with --secrets)
SEC="$ETC/secrets"
if [[ -n "$SECRETS_FROM" ]]; then
  [[ -f "$SECRETS_FROM/router.json5" ]] || { echo "install.sh: --secrets $SECRETS_FROM has no router.json5" >&2; exit 2; }
  grep -q "\"$SEC/ca.crt\"" "$SECRETS_FROM/router.json5" || note "WARNING: $SECRETS_FROM was not made with \
--installed-at $SEC: its configs name other paths"
  run install -d -m 0700 -o "$USER_NAME" -g "$USER_NAME" "$SEC"
  for f in "$SECRETS_FROM"/*; do
    case "$(basename "$f")" in ca.key) continue ;; esac
    run install -m 0600 -o "$USER_NAME" -g "$USER_NAME" "$f" "$SEC/"
  done
elif [[ -f "$SEC/router.json5" ]]; then
  note "$SEC exists: kept (add identities with $PREFIX/bin/skyservo secrets init $SEC --roles NAME=ROLE)"
  # made here before the recorder role existed: complete it (a folder from a ground station: add the
  # recorder there, `skyservo secrets init DIR`, and copy it again with --secrets)
  if [[ $RECORD -eq 1 && ! -f "$SEC/recorder.json5" ]]; then
    run "$PREFIX/bin/skyservo" secrets init "$SEC" --endpoint tls/127.0.0.1:7447
    run chown -R "$USER_NAME:$USER_NAME" "$SEC"
    run chown root:root "$SEC/ca.key"
    note "added the recorder identity to $SEC (and its policy to router.json5: restart the router)"
  fi
else
  run "$PREFIX/bin/skyservo" secrets init "$SEC" --endpoint tls/127.0.0.1:7447
  run chown -R "$USER_NAME:$USER_NAME" "$SEC"
  run chown root:root "$SEC/ca.key"
  note "made $SEC (loopback tls/127.0.0.1:7447); $SEC/ca.key is root's: move it off the vehicle if you can"
fi

# 5. units (ours: always replaced), rewritten to PREFIX and ETC when those are not the defaults
run install -d -m 0755 "$UNIT_DIR"
for u in "${UNITS[@]}"; do
  run install -m 0644 "$EDGE/$u" "$UNIT_DIR/$u"
  if [[ "$PREFIX" != /opt/skyservo || "$ETC" != /etc/skyservo ]]; then
    run sed -i -e "s|/opt/skyservo|$PREFIX|g" -e "s|/etc/skyservo|$ETC|g" "$UNIT_DIR/$u"
  fi
done

# 6. systemd
if [[ $DRY -eq 1 ]] || command -v systemctl >/dev/null 2>&1; then
  run systemctl daemon-reload
  run systemctl enable skyservo.target "${ENABLE[@]}"
  if [[ $START -eq 1 ]]; then run systemctl restart skyservo.target; fi
else
  note "no systemctl here: units installed, not enabled"
fi
note "done. Logs: journalctl -u 'skyservo-*' -f; status: systemctl status skyservo.target 'skyservo-*'"
