# Three UAV-BSs on the built-in simulator (`gcs sim --fleet fleet_configs/sim-3.yaml`),
# around the paper's Table I area (Tsinghua / Haidian, Beijing).
# Vehicle i is MAVLink system id i+1 and sends to UDP 14540+i, like PX4 SITL instance i.
name: sim-3
altitude_m: 30.0            # flight altitude above home, the same for every UAV-BS
period_s: 300.0             # T: one repositioning every 5 min (paper)
sample_interval_s: 3.0      # lambda: a UE fix every 3 s (paper)
sample_window_s: 900.0      # tau: 15 min of history feeds the predictor (paper)
exit_action: rtl            # what Ctrl-C / SIGTERM leaves airborne vehicles doing

vehicles:
  - id: uav1
    system_id: 1
    connection: udpin://127.0.0.1:14540
    home: {lat: 39.98450, lon: 116.31550, alt_amsl_m: 50.0}
  - id: uav2
    system_id: 2
    connection: udpin://127.0.0.1:14541
    home: {lat: 39.98450, lon: 116.31600, alt_amsl_m: 50.0}
  - id: uav3
    system_id: 3
    connection: udpin://127.0.0.1:14542
    home: {lat: 39.98450, lon: 116.31650, alt_amsl_m: 50.0}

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
