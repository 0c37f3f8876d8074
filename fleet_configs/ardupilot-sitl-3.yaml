# Three copters on ArduPilot SITL: start them with
#   sitl/launch/ardupilot_sitl.sh --ardupilot ~/ardupilot --count 3 --home 39.9845,116.3160,50
# which runs `sim_vehicle.py -v ArduCopter -I i --sysid i+1 --no-mavproxy` per copter.
# Instance i serves MAVLink on TCP 5760+10*i (SERIAL0), so the ground side connects with
# tcpout://127.0.0.1:5760+10*i. SYSID_THISMAV = i+1. Reposition uses GUIDED mode on ArduPilot.
name: ardupilot-sitl-3
altitude_m: 30.0            # flight altitude above home, the same for every UAV-BS
period_s: 300.0             # T: one repositioning every 5 min (paper)
sample_interval_s: 3.0      # lambda: a UE fix every 3 s (paper)
sample_window_s: 900.0      # tau: 15 min of history feeds the predictor (paper)
exit_action: rtl            # what Ctrl-C / SIGTERM leaves airborne vehicles doing

vehicles:
  - id: uav1
    system_id: 1
    connection: tcpout://127.0.0.1:5760
    home: {lat: 39.98450, lon: 116.31600, alt_amsl_m: 50.0}
    autopilot: ardupilot
  - id: uav2
    system_id: 2
    connection: tcpout://127.0.0.1:5770
    home: {lat: 39.98450, lon: 116.31606, alt_amsl_m: 50.0}
    autopilot: ardupilot
  - id: uav3
    system_id: 3
    connection: tcpout://127.0.0.1:5780
    home: {lat: 39.98450, lon: 116.31612, alt_amsl_m: 50.0}
    autopilot: ardupilot

airframes:
  default:
    battery_wh: 150.0
    cruise_speed_m_s: 10.0

geofence:                   # closed ring: the last vertex repeats the first
  inclusion:
    - [39.9755, 116.3030]
    - [39.9755, 116.3290]
    - [39.9935, 116.3290]
    - [39.9935, 116.3030]
    - [39.9755, 116.3030]
  exclusions: []
  margin_m: 10.0
  max_alt_m: 120.0
  action: rtl

battery:
  min_start_pct: 60.0
  reserve_pct: 25.0
  low_pct: 20.0

placement:
  environment: urban
  carrier_hz: 2.0e9
  max_path_loss_db: 100.0
  bandwidth_hz: 20.0e6
  min_rate_hz: 0.5e6        # -> at most 40 UEs per UAV-BS

prediction:
  model: esn                # the shipped synthetic-trained ESN (3 s steps, 15 min -> 5 min); or esn:PATH.npz, cv, last, kalman
  history_s: 900.0
  horizon_s: 300.0
  step_s: 3.0
  blend: [cv]               # the guard blends the ESN with constant velocity per UE and lead, by their record

feed:
  kind: synthetic
  ues: 60
  seed: 1

timeouts:
  connect_s: 30.0
  command_s: 5.0
  takeoff_s: 60.0
  arrival_s: 300.0
  link_lost_s: 3.0
