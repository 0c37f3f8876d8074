#!/usr/bin/env bash
# Start N PX4 SITL instances with the SIH physics (no Gazebo) from a user's PX4 build, for
# fleet_configs/px4-sitl-3.yaml or (--count 12) px4-sitl-12.yaml. Instance i: MAV_SYS_ID i+1, API link
# to UDP 14540+i for i <= 9; instances 10 and up all send to UDP 14549 (PX4's px4-rc.mavlink), which the
# service shares as one link and tells apart by system id.
# It records the PIDs it starts in $RUN_DIR/pids and `--stop` kills only those: never a
# process it did not start.
#
# usage: sitl/launch/px4_sih.sh --px4 ~/PX4-Autopilot [--count 3] [--home LAT,LON,ALT] [--spread-m 5]
#        sitl/launch/px4_sih.sh --px4 ~/PX4-Autopilot --count 12     # fleet_configs/px4-sitl-12.yaml
#        sitl/launch/px4_sih.sh --stop
set -euo pipefail

PX4_DIR="" COUNT=3 HOME_LL="39.9845,116.3160,50" SPREAD_M=5 STOP=0
RUN_DIR="${GCS_SITL_RUN_DIR:-${XDG_RUNTIME_DIR:-/tmp}/gcs-px4-sih}"
while [ $# -gt 0 ]; do
  case "$1" in
    --px4) PX4_DIR="$2"; shift 2 ;;
    --count) COUNT="$2"; shift 2 ;;
    --home) HOME_LL="$2"; shift 2 ;;
    --spread-m) SPREAD_M="$2"; shift 2 ;;
    --stop) STOP=1; shift ;;
    -h|--help) sed -n '2,8p' "$0"; exit 0 ;;
    *) echo "error: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done

stop_started() {
  [ -f "$RUN_DIR/pids" ] || { echo "nothing to stop (no $RUN_DIR/pids)"; return 0; }
  while read -r pid; do
    # Only signal a PID that is still the px4 we started (PIDs get reused).
    if [ -n "$pid" ] && [ "$(ps -o comm= -p "$pid" 2>/dev/null)" = "px4" ]; then kill -TERM "$pid" && echo "stopped px4 pid $pid"; fi
  done < "$RUN_DIR/pids"
  rm -f "$RUN_DIR/pids"
}
if [ "$STOP" = 1 ]; then stop_started; exit 0; fi

[ -n "$PX4_DIR" ] || { echo "error: --px4 DIR (a PX4-Autopilot checkout built with 'make px4_sitl') is required" >&2; exit 2; }
BIN="$PX4_DIR/build/px4_sitl_default/bin/px4"
[ -x "$BIN" ] || { echo "error: $BIN not found: build it with 'cd $PX4_DIR && make px4_sitl'" >&2; exit 2; }
[ -f "$RUN_DIR/pids" ] && { echo "error: instances from an earlier run may still be up; run '$0 --stop' first" >&2; exit 2; }
IFS=, read -r LAT LON ALT <<< "$HOME_LL"
mkdir -p "$RUN_DIR"

for i in $(seq 0 $((COUNT - 1))); do
  # Homes spread east by SPREAD_M metres per instance (same rule as `gcs sim --spread`).
  LON_I=$(python3 -c "from pyproj import Geod; print(Geod(ellps='WGS84').fwd($LON, $LAT, 90, $i*$SPREAD_M)[0])")
  WD="$RUN_DIR/instance_$i"; mkdir -p "$WD"
  ( cd "$WD" && PX4_SYS_AUTOSTART=10040 PX4_SIMULATOR=sihsim PX4_SIM_MODEL=sihsim_quadx \
      PX4_HOME_LAT="$LAT" PX4_HOME_LON="$LON_I" PX4_HOME_ALT="$ALT" \
      exec "$BIN" -i "$i" -d "$PX4_DIR/build/px4_sitl_default/etc" >out.log 2>err.log ) &
  echo $! >> "$RUN_DIR/pids"
  PORT=$((i <= 9 ? 14540 + i : 14549))
  echo "px4 instance $i: pid $!, system id $((i + 1)), API link udp $PORT, home $LAT,$LON_I,$ALT, log $WD/out.log"
done
echo "stop them with: $0 --stop"
