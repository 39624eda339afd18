# yaml-language-server: $schema=./mission.schema.json
# Three chained legs round a 6 m square at 2-3 m, holding 2 s in each target (stay_s), with a
# few scripted (virtual) obstacles crossing the legs. Each leg starts where the last one ended
# (its start ball contains the previous target centre), so no transit is flown between legs.
# Virtual obstacle time = s since the first leg's clock started; the legs' nominal starts on
# that clock are 0, 14 and 28 s (t_c + stay of the legs before).
name: multi_leg
frame: enu
vehicle:
  profile: quad_3d
takeoff:
  altitude_m: 2.0
legs:
  - name: east
    start: {centre_m: [1.0, 1.0, 2.0], radius_m: 1.0}
    target: {centre_m: [7.0, 1.0, 2.5], radius_m: 1.0}
    t_c_s: 12.0
    stay_s: 2.0
  - name: north
    start: {centre_m: [7.0, 1.0, 2.5], radius_m: 1.0}
    target: {centre_m: [7.0, 7.0, 3.0], radius_m: 1.0}
    t_c_s: 12.0
    stay_s: 2.0
  - name: west
    start: {centre_m: [7.0, 7.0, 3.0], radius_m: 1.0}
    target: {centre_m: [1.0, 7.0, 2.0], radius_m: 1.0}
    t_c_s: 12.0
    stay_s: 2.0
after_last_leg: land
geofence:
  lo_m: [-0.5, -0.5, 0.5]
  hi_m: [8.5, 8.5, 4.5]
obstacles:
  virtual:
    # crosses leg "east" northward at x = 4 around t = 6 s
    - {id: 1, kind: constant_velocity, radius_m: 0.4, start_m: [4.0, -2.0, 2.25],
       velocity_mps: [0.0, 0.5, 0.0]}
    # orbits next to leg "north" (t = 14..26 s), crossing its line x = 7 twice a lap
    - {id: 2, kind: circle, radius_m: 0.4, centre_m: [6.2, 4.0, 2.75], orbit_radius_m: 1.0,
       period_s: 12.0}
    # bounces north-south across leg "west" (t = 28..40 s) at x = 4
    - {id: 3, kind: bounce, radius_m: 0.4, start_m: [4.0, 5.0, 2.5], velocity_mps: [0.0, 0.4, 0.0],
       box_min_m: [4.0, 4.5, 2.5], box_max_m: [4.0, 9.5, 2.5]}
log:
  dir: logs/multi_leg
