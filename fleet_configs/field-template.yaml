# Field-trial template. Copy it, fill in EVERY value marked CHANGE, and run
#   gcs ops preflight --fleet my-field.yaml
# before anything flies. Nothing here is a safe default for your site.
name: field-CHANGE
altitude_m: 40.0            # CHANGE: above home; check local rules (and geofence.max_alt_m below)
period_s: 300.0             # T: how often the fleet repositions
sample_interval_s: 3.0      # lambda: UE fix interval
sample_window_s: 900.0      # tau: history the predictor needs (the ESN was trained on 15 min)
exit_action: rtl            # on Ctrl-C / SIGTERM: hold | rtl | land

vehicles:
  # A telemetry radio on USB (SiK / RFD900): serial://DEVICE:BAUD. Several vehicles on ONE radio or mesh:
  # give each the same connection string and its own system_id (ids must be unique per connection).
  - id: bs-alpha
    system_id: 1            # CHANGE: must equal the vehicle's MAV_SYS_ID / SYSID_THISMAV
    connection: serial:///dev/ttyUSB0:57600
    home: {lat: 0.0, lon: 0.0, alt_amsl_m: 0.0}   # CHANGE: launch point; alt = ground AMSL
    airframe: x500
    autopilot: px4
  # A companion computer or IP radio forwarding MAVLink to this ground station over UDP.
  # CHANGE 0.0.0.0 to this station's address on the radio network (never listen on every interface),
  # and enable MAVLink 2 signing on the link (docs/ops.md, "MAVLink spoofing").
  - id: bs-bravo
    system_id: 2
    connection: udpin://0.0.0.0:14541
    home: {lat: 0.0, lon: 0.0, alt_amsl_m: 0.0}   # CHANGE
    airframe: x500
    autopilot: ardupilot

airframes:
  x500:                     # CHANGE: measure, do not guess. Energy model: Zeng et al. 2019.
    weight_n: 20.0          # mass * 9.81 with payload (the base-station radio!)
    battery_wh: 80.0        # usable energy: nominal Wh x ~0.8 for a healthy pack
    cruise_speed_m_s: 8.0
    max_speed_m_s: 12.0
    climb_rate_m_s: 2.0
    descent_rate_m_s: 1.0

geofence:                   # CHANGE: the approved flight area; closed ring (last vertex = first)
  inclusion:
    - [0.0000, 0.0000]
    - [0.0000, 0.0100]
    - [0.0100, 0.0100]
    - [0.0100, 0.0000]
    - [0.0000, 0.0000]
  exclusions: []            # e.g. roads, buildings, crowds: each a closed ring
  margin_m: 15.0            # targets are kept this far inside the boundary
  max_alt_m: 100.0
  action: rtl               # what the autopilot does on a breach

battery:
  min_start_pct: 90.0       # do not launch on a part-charged pack
  reserve_pct: 30.0         # left after reaching a target, hovering one period and flying home
  low_pct: 25.0             # a report below this sends the vehicle home

placement:
  environment: suburban     # suburban | urban | dense_urban | high_rise_urban
  carrier_hz: 2.4e9
  max_path_loss_db: 95.0
  bandwidth_hz: 20.0e6
  min_rate_hz: 1.0e6

prediction:
  model: cv                 # or esn:PATH/TO/model.npz trained with `gcs predict train`
  history_s: 900.0
  horizon_s: 300.0
  step_s: 3.0

feed:
  kind: udp                 # UE fixes as JSON lines, one per datagram
  bind: 127.0.0.1:47800     # CHANGE to the interface your UE gateway sends to
  # Off loopback, anyone who can reach the port can report UEs: sign the datagrams (docs/ops.md, "The UE feed")
  # key_file: /etc/gcs/feed.keys   # PRODUCER KEY lines (openssl rand -hex 32), readable by the service only
  # allow_from: [10.1.0.7]         # and/or only these senders

timeouts:
  connect_s: 60.0
  command_s: 5.0
  takeoff_s: 90.0
  arrival_s: 300.0
  link_lost_s: 5.0
