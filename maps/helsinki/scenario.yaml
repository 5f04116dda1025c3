# RISoUAV scenario from OpenStreetMap (risouav map import; see the map README).
# Local ENU frame at `origin`, metres, seconds, radians.
name: "helsinki"
description: "OpenStreetMap city imported by `risouav map import` from Helsinki.osm.pbf, bbox S,W,N,E = 60.1642,24.9352,60.1712,24.9534: 193 building footprints, 1295 street edges. Map data (c) OpenStreetMap contributors, ODbL 1.0."

origin: {lat: 60.1677, lon: 24.9443, alt: 0.0}   # bbox centre

map:
  # 193 footprints from 307 OSM buildings (heights: 6 tagged, 97 from levels x 3 m, 204 default)
  buildings: buildings.geojson
  streets: streets.json          # drivable street graph (risouav route)
  bounds: [[-505.15, -389.92], [505.15, 389.95]]   # the bbox, in ENU

base_stations:
  # a 5 m mast on the tallest roof of >= 100 m^2: osm-w123525580+1, 70 m (pole of inaccessibility of its footprint)
  - id: bs0
    position: [-313.25, 10.83, 75.00]
    tx_power_dbm: 30.0

route:
  id: "osm-route"
  # risouav route --from 60.166354,24.94394 --to 60.164738,24.950244: 646 m of streets in 77.5 s,
  # 9 legs of 36-90 m (>= 2 r), at most 8.3 m/s
  points: [[-22.31, -148.43], [-23.84, -112.47], [37.77, -70.00], [97.26, -62.84], [184.82, -59.01], [190.08, -148.86], [195.70, -238.68], [200.69, -328.54], [259.51, -325.89], [317.60, -324.74]]
  segment_times: [4.32, 8.99, 7.21, 10.56, 10.80, 10.80, 10.80, 7.08, 6.97]
  mt_height: 1.5

uav:
  # above R[0], over the roofs next to it (risouav route sets it)
  start: [-22.31, -148.43, 60.0]
  start_yaw: 1.6133

# limits, planner, channel, energy: maps/dense_urban's values (the paper's; the reasons are
# in that file's comments), not tuned to this city: Stage 1 plans with them (map README).
limits:
  # V_max 12, U_max 8 m/s, W_max pi/6 rad per Stage 2 slot (paper); PX4's default
  # multicopter accelerations
  v_max: 12.0
  u_max: 8.0
  w_max_per_slot: 0.5235987755982988
  v_dot_max: 5.0
  u_dot_max: 3.0
  w_dot_max: 6.0
  z_min: 35.0
  z_max: 130.0
  clearance: 3.0

planner:
  samples_per_point: 6
  sphere_radius: 15.0
  max_offset: 50.0
  slots_per_segment: 25
  samples_per_slot: 20
  seed: 7
  max_draws: 5000
  los_margin: 3.0
  smoothness: 1000.0

channel:
  p_bs_dbm: 30.0
  noise_dbm: -80.0
  rho_db: 10.0
  gamma: 2.5
  wavelength: 0.01
  element_spacing: 0.005
  num_elements: 256
  snr_min_db: 0.0
  heading_model: geometric

energy:
  alpha_1: 1.0
  alpha_2: 0.5
  literal_sum: false
