# yaml-language-server: $schema=./mission.schema.json
# A first flight of the STT stack on a real vehicle: small, low, slow, two slow virtual obstacles.
#
# Why each margin is what it is:
# * profile first_flight (core/profiles.py): centre speed <= 0.6 m/s, centre acceleration
#   <= 0.8 m/s^2, accelerations <= 2 m/s^2, vehicle radius 0.3 m (every obstacle and the fence
#   are inflated by it), collision guard braking at 2 m/s^2.
# * Area: a 6 m x 6 m box, home at (0, 0) 1.5 m inside its south-west corner. The tube needs
#   max(rho_max, wall activation) + vehicle radius = 0.9 + 0.3 = 1.2 m between S / T and every
#   face (the loader checks it); S and T sit 1.5 m from the nearest faces, 0.3 m to spare.
# * Altitude 2.5 m: high enough to stay out of ground effect and clear of people's heads,
#   low enough that a fall is survivable for the airframe; the fence's floor at 1.0 m and
#   ceiling at 4.0 m leave 1.5 m above and below the flight level (> 1.2 m).
# * S is centred on the takeoff point (home, 2.5 m up): no transit before the leg.
# * t_c = 20 s for 4.24 m: 0.21 m/s on average, half of the 0.42 m/s the profile allows
#   (0.7 x 0.6 m/s), so the tube has time in hand for the detours round the obstacles;
#   k1 t_c = 0.125 x 20 = 2.5 > 1 (the paper's condition, with margin).
# * Obstacles: 0.3 m balls at 0.15-0.2 m/s (walking pace is 1.4 m/s) crossing the straight
#   line near the middle of the leg; each is > 1.5 m from S at t = 0 and from T at t_c.
#   They are virtual: nothing physical is in the way, the vehicle avoids where they would be.
# * stay_s = 5: hover in T long enough to see the tube hold the vehicle there, then land.
# * Failsafes: the defaults (link loss 1.5 s -> land, pose stale 0.2 s -> land, tube exit
#   0.3 m -> hold, geofence -> hold); expected PX4 params refuse to fly if offboard loss is
#   not configured as Hold (COM_OBL_RC_ACT = 5).
name: first_flight
frame: enu
vehicle:
  profile: first_flight
takeoff:
  altitude_m: 2.5
  timeout_s: 30.0
legs:
  - name: across
    start: {centre_m: [0.0, 0.0, 2.5], radius_m: 1.0}
    target: {centre_m: [3.0, 3.0, 2.5], radius_m: 1.0}
    t_c_s: 20.0
    stay_s: 5.0
    start_late_margin_s: 15.0
after_last_leg: land
geofence:
  lo_m: [-1.5, -1.5, 1.0]
  hi_m: [4.5, 4.5, 4.0]
  action: hold
obstacles:
  # time: s since the leg's clock started
  virtual:
    # drifts south-east across the line, at (1.6, 1.4) near t = 10 s
    - {id: 1, kind: constant_velocity, radius_m: 0.3, start_m: [0.6, 2.9, 2.5],
       velocity_mps: [0.1, -0.15, 0.0]}
    # drifts north-west across the line, at (1.8, 2.0) near t = 12 s
    - {id: 2, kind: constant_velocity, radius_m: 0.3, start_m: [3.6, -0.4, 2.5],
       velocity_mps: [-0.15, 0.2, 0.0]}
log:
  dir: logs/first_flight
