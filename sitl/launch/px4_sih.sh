#!/usr/bin/env bash
# Start N PX4 SITL instances with the SIH physics (no Gazebo) from a PX4 build, for
# fleet_configs/px4-sitl-3.yaml or (--count 12) px4-sitl-12.yaml. Instance i: MAV_SYS_ID i+1, API link
# to UDP 14540+i for i <= 9; instances 10 and up all send to UDP 14549 (PX4's px4-rc.mavlink), which the
# service shares as one link and tells apart by system id. Every instance also sends to UDP 14550 (GCS link).
# It records the PIDs it starts in $RUN_DIR/pids and `--stop` stops only those: never a
# process it did not start.
#
# usage: sitl/launch/px4_sih.sh --px4 DIR|TARBALL [--count 3] [--first 0] [--home LAT,LON,ALT] [--spread-m 5]
#        sitl/launch/px4_sih.sh --px4 ~/PX4-Autopilot --count 12        # fleet_configs/px4-sitl-12.yaml
#        sitl/launch/px4_sih.sh --px4 px4-sitl-sih.tar.xz --count 3      # a prebuilt SITL tarball, unpacked once
#        sitl/launch/px4_sih.sh --px4 ~/PX4-Autopilot --first 1 --count 1   # (re)start instance 1 alone
#        sitl/launch/px4_sih.sh --stop
# DIR holds build/px4_sitl_default/{bin/px4,etc} (a PX4-Autopilot checkout after 'make px4_sitl', or the
# unpacked tarball). RUN_DIR: $GCS_SITL_RUN_DIR, else $XDG_RUNTIME_DIR/gcs-px4-sih, else /tmp/gcs-px4-sih.
set -euo pipefail

#: instances started at once: 12 ran together on a 2-core machine (load ~4.7 while booting); the
#: fleet files cover 3 and 12, and PX4 gives instances from 10 up one shared port (14549).
MAX_COUNT=12
PX4_DIR="" COUNT=3 FIRST=0 HOME_LL="39.9845,116.3160,50" SPREAD_M=5 STOP=0
RUN_DIR="${GCS_SITL_RUN_DIR:-${XDG_RUNTIME_DIR:-/tmp}/gcs-px4-sih}"
die() { echo "error: $*" >&2; exit 2; }
while [ $# -gt 0 ]; do
  case "$1" in
    --px4) PX4_DIR="${2:-}"; shift 2 ;;
    --count) COUNT="${2:-}"; shift 2 ;;
    --first) FIRST="${2:-}"; shift 2 ;;
    --home) HOME_LL="${2:-}"; shift 2 ;;
    --spread-m) SPREAD_M="${2:-}"; shift 2 ;;
    --stop) STOP=1; shift ;;
    -h|--help) sed -n '2,16p' "$0"; exit 0 ;;
    *) die "unknown argument $1 (see --help)" ;;
  esac
done

# A px4 that is still running (a killed one may linger as a zombie until its parent reaps it).
alive_px4() {
  [ -n "$1" ] && [ "$(ps -o comm= -p "$1" 2>/dev/null)" = "px4" ] && [[ "$(ps -o stat= -p "$1" 2>/dev/null)" != Z* ]]
}

stop_started() {
  [ -f "$RUN_DIR/pids" ] || { echo "nothing to stop (no $RUN_DIR/pids)"; return 0; }
  while read -r _inst pid; do
    # Only signal a PID that is still a px4 (PIDs get reused).
    if alive_px4 "$pid"; then kill -TERM "$pid" && echo "stopped px4 pid $pid"; fi
  done < "$RUN_DIR/pids"
  rm -f "$RUN_DIR/pids"
}
if [ "$STOP" = 1 ]; then stop_started; exit 0; fi

[[ "$COUNT" =~ ^[0-9]+$ ]] && [ "$COUNT" -ge 1 ] && [ "$COUNT" -le "$MAX_COUNT" ] \
  || die "--count $COUNT: give 1 to $MAX_COUNT (instances started at once; more were not run on this machine kind)"
[[ "$FIRST" =~ ^[0-9]+$ ]] && [ $((FIRST + COUNT)) -le 254 ] || die "--first $FIRST: give 0 to $((254 - COUNT))"
[[ "$SPREAD_M" =~ ^[0-9]+([.][0-9]+)?$ ]] || die "--spread-m $SPREAD_M: a distance in metres"
IFS=, read -r LAT LON ALT <<< "$HOME_LL"
num='^-?[0-9]+([.][0-9]+)?$'
[[ "$LAT" =~ $num && "$LON" =~ $num && "${ALT:-}" =~ $num ]] || die "--home $HOME_LL: give LAT,LON,ALT in degrees and metres"
[ -n "$PX4_DIR" ] || die "--px4 DIR (a PX4 build: build/px4_sitl_default/bin/px4) or a prebuilt SITL tarball is required"
mkdir -p "$RUN_DIR"
if [ -f "$PX4_DIR" ] && [[ "$PX4_DIR" == *.tar.* ]]; then
  # a prebuilt tarball: unpacked once into the run directory (shared/ copies are read-only)
  if [ ! -x "$RUN_DIR/px4/build/px4_sitl_default/bin/px4" ]; then
    mkdir -p "$RUN_DIR/px4" && tar -xJf "$PX4_DIR" -C "$RUN_DIR/px4" || die "$PX4_DIR: cannot unpack"
  fi
  PX4_DIR="$RUN_DIR/px4"
fi
[ -d "$PX4_DIR" ] || die "--px4 $PX4_DIR: no such directory"
BIN="$PX4_DIR/build/px4_sitl_default/bin/px4"
ETC="$PX4_DIR/build/px4_sitl_default/etc"
[ -x "$BIN" ] && [ -d "$ETC" ] || die "$PX4_DIR holds no PX4 SITL build ($BIN or $ETC missing): build it with 'cd $PX4_DIR && make px4_sitl', or pass a prebuilt tarball"

# An instance already running from an earlier start is refused (its ports would clash).
if [ -f "$RUN_DIR/pids" ]; then
  while read -r inst pid; do
    if [ "$inst" -ge "$FIRST" ] && [ "$inst" -lt $((FIRST + COUNT)) ] && alive_px4 "$pid"; then
      die "px4 instance $inst (pid $pid) is still up from an earlier start; run '$0 --stop' first"
    fi
  done < "$RUN_DIR/pids"
fi

# Homes spread east by SPREAD_M metres per instance (the rule of `gcs sim --spread`), on the WGS84 ellipsoid
# with pyproj: the project's own Python (GCS_PYTHON, the active or the repository's venv, the one `gcs` runs on),
# never whichever python3 is first on PATH.
find_python() {
  local here c
  here="$(cd "$(dirname "$0")/../.." && pwd)"
  for c in "${GCS_PYTHON:-}" "${VIRTUAL_ENV:+$VIRTUAL_ENV/bin/python}" "$here/.venv/bin/python" \
           "$(command -v gcs >/dev/null 2>&1 && sed -n '1s/^#!//p' "$(command -v gcs)")" python3; do
    if [ -n "$c" ] && "$c" -c 'import pyproj' >/dev/null 2>&1; then echo "$c"; return 0; fi
  done
  return 1
}
PY="$(find_python)" || die "no Python with pyproj for the home spread: activate the project's venv (pip install -e .) or set GCS_PYTHON"
mapfile -t LONS < <("$PY" -c "
import sys
from pyproj import Geod
lat, lon, spread, first, count = float(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
for i in range(first, first + count):
    print(repr(Geod(ellps='WGS84').fwd(lon, lat, 90.0, i * spread)[0]))
" "$LAT" "$LON" "$SPREAD_M" "$FIRST" "$COUNT") || die "computing the homes failed"

for k in $(seq 0 $((COUNT - 1))); do
  i=$((FIRST + k))
  LON_I="${LONS[$k]}"
  WD="$RUN_DIR/instance_$i"; mkdir -p "$WD"
  ( cd "$WD" && PX4_SYS_AUTOSTART=10040 PX4_SIMULATOR=sihsim PX4_SIM_MODEL=sihsim_quadx \
      PX4_HOME_LAT="$LAT" PX4_HOME_LON="$LON_I" PX4_HOME_ALT="$ALT" \
      exec "$BIN" -i "$i" -d "$ETC" >out.log 2>err.log ) &
  echo "$i $!" >> "$RUN_DIR/pids"
  PORT=$((i <= 9 ? 14540 + i : 14549))
  echo "px4 instance $i: pid $!, system id $((i + 1)), API link udp $PORT, home $LAT,$LON_I,$ALT, log $WD/out.log"
done
echo "stop them with: $0 --stop"
