# Twelve UAV-BSs on real PX4 SITL (SIH, no Gazebo): start them with
#   sitl/launch/px4_sih.sh --px4 ~/PX4-Autopilot --count 12 --home 39.9845,116.3160,50
# PX4 instance i has MAV_SYS_ID = i+1; instances 0-9 send their API link to UDP 14540+i,
# instances 10 and 11 send to UDP 14549 too (PX4's px4-rc.mavlink), so uav10, uav11 and uav12 share one
# connection: the service opens it once and binds each vehicle to its system id.
# The ground side listens on loopback only (127.0.0.1): nothing off this host can feed it MAVLink.
# Homes must match PX4_HOME_* of each instance (the launcher spreads them 5 m apart east).
name: px4-sitl-12
altitude_m: 30.0            # flight altitude above home, the same for every UAV-BS
period_s: 300.0             # T: one repositioning every 5 min (paper)
sample_interval_s: 3.0      # lambda: a UE fix every 3 s (paper)
sample_window_s: 900.0      # tau: 15 min of history feeds the predictor (paper)
exit_action: rtl            # what Ctrl-C / SIGTERM leaves airborne vehicles doing

vehicles:
  - id: uav1
    system_id: 1
    connection: udpin://127.0.0.1:14540
    home: {lat: 39.98450, lon: 116.31600, alt_amsl_m: 50.0}
    autopilot: px4
  - id: uav2
    system_id: 2
    connection: udpin://127.0.0.1:14541
    home: {lat: 39.98450, lon: 116.31606, alt_amsl_m: 50.0}
    autopilot: px4
  - id: uav3
    system_id: 3
    connection: udpin://127.0.0.1:14542
    home: {lat: 39.98450, lon: 116.31612, alt_amsl_m: 50.0}
    autopilot: px4
  - id: uav4
    system_id: 4
    connection: udpin://127.0.0.1:14543
    home: {lat: 39.98450, lon: 116.31618, alt_amsl_m: 50.0}
    autopilot: px4
  - id: uav5
    system_id: 5
    connection: udpin://127.0.0.1:14544
    home: {lat: 39.98450, lon: 116.31624, alt_amsl_m: 50.0}
    autopilot: px4
  - id: uav6
    system_id: 6
    connection: udpin://127.0.0.1:14545
    home: {lat: 39.98450, lon: 116.31630, alt_amsl_m: 50.0}
    autopilot: px4
  - id: uav7
    system_id: 7
    connection: udpin://127.0.0.1:14546
    home: {lat: 39.98450, lon: 116.31636, alt_amsl_m: 50.0}
    autopilot: px4
  - id: uav8
    system_id: 8
    connection: udpin://127.0.0.1:14547
    home: {lat: 39.98450, lon: 116.31642, alt_amsl_m: 50.0}
    autopilot: px4
  - id: uav9
    system_id: 9
    connection: udpin://127.0.0.1:14548
    home: {lat: 39.98450, lon: 116.31648, alt_amsl_m: 50.0}
    autopilot: px4
  - id: uav10
    system_id: 10
    connection: udpin://127.0.0.1:14549
    home: {lat: 39.98450, lon: 116.31654, alt_amsl_m: 50.0}
    autopilot: px4
  - id: uav11
    system_id: 11
    connection: udpin://127.0.0.1:14549   # instances >= 10 send here too: one shared link, by system id
    home: {lat: 39.98450, lon: 116.31660, alt_amsl_m: 50.0}
    autopilot: px4
  - id: uav12
    system_id: 12
    connection: udpin://127.0.0.1:14549
    home: {lat: 39.98450, lon: 116.31666, alt_amsl_m: 50.0}
    autopilot: px4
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
