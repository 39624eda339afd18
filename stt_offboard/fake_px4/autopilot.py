"""FakePx4: a pure state machine that behaves, as far as a MAVLink companion can tell, like PX4.

No sockets, no clock: :meth:`FakePx4.receive` takes a decoded MAVLink message and the time,
:meth:`FakePx4.step` advances the vehicle to a time and returns the messages PX4 would have sent
meanwhile. The asyncio shell (``server.py``) only moves bytes.

Which PX4 rule each part reproduces, and from which PX4 source file, is tabled in
``docs/fake_px4.md``. The short version:

* Commander (src/modules/commander/Commander.cpp, ModeUtil/, failsafe/failsafe.cpp,
  HealthAndArmingChecks/checks/offboardCheck.cpp): modes, arming, two ACKs for DO_SET_MODE,
  the offboard-loss mode fallback that keeps the *intended* mode OFFBOARD, auto-disarm.
* MAVLink receiver (src/modules/mavlink/mavlink_receiver.cpp): setpoint parsing and proof of
  life (see ``offboard.py``), command targeting, TIMESYNC, parameters, message intervals.
* Streams (src/modules/mavlink/streams/*.hpp): telemetry content and validity gating.
* Vehicle: the project's :class:`PointMassQuad` (one model in the project) behind PX4-like
  position/velocity loops (``control.py``) and a first-order tilt response on the horizontal
  command (PX4's attitude loop); by default it is PX4 SITL's SIH quadrotor: linear drag
  SIH_KDV / SIH_MASS = 1/s, a hover-thrust estimate 2.5 % high, so acceleration offboard
  setpoints (open loop) with afz = 0 slowly climb (PX4 issue #26693 has the other sign).
  ``FakePx4Config.idealised()`` is the drag-free, fast, sinking vehicle of earlier versions.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stt_offboard.core.types import FloatArray
from stt_offboard.fake_px4.control import (
    LoopGains,
    PositionVelocityLoop,
    dcm_to_quaternion,
    tilt_attitude,
)
from stt_offboard.fake_px4.faults import Fault, FaultSchedule, Scenario
from stt_offboard.fake_px4.obstacles import ObstacleScript, ScenarioObstacle
from stt_offboard.fake_px4.offboard import TrajectorySetpoint, parse_set_position_target_local_ned
from stt_offboard.fake_px4.params import ParamError, ParamStore
from stt_offboard.fake_px4.streams import (
    ALTITUDE,
    ATTITUDE,
    ATTITUDE_QUATERNION,
    ATTITUDE_TARGET,
    BATTERY_STATUS,
    DISTANCE_SENSOR,
    ESTIMATOR_STATUS,
    EXTENDED_SYS_STATE,
    GLOBAL_POSITION_INT,
    GPS_RAW_INT,
    HEARTBEAT,
    HIGHRES_IMU,
    HOME_POSITION,
    LOCAL_POSITION_NED,
    MISSION_CURRENT,
    ODOMETRY,
    PING,
    POSITION_TARGET_LOCAL_NED,
    SCALED_PRESSURE,
    SERVO_OUTPUT_RAW,
    SYS_STATUS,
    SYSTEM_TIME,
    TIMESYNC,
    VFR_HUD,
    VIBRATION,
    StreamScheduler,
)
from stt_offboard.link import px4_modes as pm
from stt_offboard.link.px4_modes import Px4Mode
from stt_offboard.sim.obstacles import ConstantVelocity, ObstacleSpec
from stt_offboard.sim.vehicle import DisturbanceParams, PointMassQuad, QuadModelParams

# --- MAVLink constants used here (values from common.xml) ---
MAV_TYPE_QUADROTOR = 2
MAV_AUTOPILOT_PX4 = 12
MAV_STATE_STANDBY, MAV_STATE_ACTIVE, MAV_STATE_CRITICAL = 3, 4, 5
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_AUTO_ENABLED = 4
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED = 64
MAV_MODE_FLAG_SAFETY_ARMED = 128

MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4

MAV_LANDED_STATE_UNDEFINED = 0
MAV_LANDED_STATE_ON_GROUND = 1
MAV_LANDED_STATE_IN_AIR = 2
MAV_LANDED_STATE_TAKEOFF = 3
MAV_LANDED_STATE_LANDING = 4

MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_GET_HOME_POSITION = 410
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
FORCE_MAGIC = 21196

MAV_SEVERITY_CRITICAL, MAV_SEVERITY_WARNING, MAV_SEVERITY_INFO = 2, 4, 6
MAV_FRAME_LOCAL_NED = 1
MAV_ESTIMATOR_TYPE_AUTOPILOT = 8
STT_OBSTACLE_ACTION_ADD, STT_OBSTACLE_ACTION_UPDATE = 0, 1
MSG_ID_AUTOPILOT_VERSION = 148

# SYS_STATUS sensor bits (MAV_SYS_STATUS_SENSOR) as PX4 SITL reports them
S_GYRO, S_ACCEL, S_MAG, S_BARO, S_GPS = 1, 2, 4, 8, 32
S_MOTORS, S_AHRS, S_BATTERY, S_PREARM = 0x8000, 0x200000, 0x2000000, 0x10000000
S_RC = 0x10000
SENSORS_PRESENT = (S_GYRO | S_ACCEL | S_MAG | S_BARO | S_GPS | S_MOTORS | S_AHRS | S_BATTERY
                   | S_PREARM)

# ESTIMATOR_STATUS flags (ESTIMATOR_STATUS_FLAGS)
EKF_ATTITUDE = 1
EKF_GOOD = 1 | 2 | 4 | 8 | 16 | 32 | 256 | 512
EKF_CONST_POS_MODE = 128  # ekf_helper.cpp: fake_pos || valid_fake_pos || vehicle_at_rest

# AUTOPILOT_VERSION.capabilities as PX4 announces them (mavlink_main.cpp get_capabilities),
# without FTP and terrain, which the fake does not serve.
CAPABILITIES = 1 | 2 | 4 | 8 | 16 | 64 | 128 | 256 | 8192 | 16384 | 32768
PX4_VERSION_1_16_0 = (1 << 24) | (16 << 16) | (0 << 8) | 255  # FIRMWARE_VERSION_TYPE_OFFICIAL

GRAVITY_MPS2 = 9.80665
EARTH_RADIUS_M = 6_371_000.0

ACRO = Px4Mode(pm.MainMode.ACRO)
_MANUAL_MODES = {pm.POSCTL, pm.ALTCTL, pm.MANUAL, pm.STABILIZED, ACRO}
_AUTO_SUBS = {pm.AutoSubMode.TAKEOFF, pm.AutoSubMode.LOITER, pm.AutoSubMode.MISSION,
              pm.AutoSubMode.RTL, pm.AutoSubMode.LAND}
_NEEDS_POSITION = {pm.AUTO_LOITER, pm.AUTO_TAKEOFF, pm.AUTO_RTL, pm.POSCTL, pm.AUTO_MISSION}
_PREVENTS_ARMING = {pm.AUTO_RTL, pm.AUTO_LAND, Px4Mode(pm.MainMode.TERMINATION)}
TERMINATION = Px4Mode(pm.MainMode.TERMINATION)


def _f(x: object, default: float = math.nan) -> float:
    try:
        v = float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return default
    return v


def _u8(x: object) -> int:
    """Commander's cast of a float param to uint8 (NaN/∞/out of range → 0)."""
    v = _f(x)
    if not math.isfinite(v) or v < 0.0 or v > 255.0:
        return 0
    return int(v)


@dataclass(frozen=True, slots=True)
class FakePx4Config:
    """Everything tunable about the fake; defaults are PX4 v1.16 SITL unless noted."""

    sysid: int = 1
    compid: int = 1
    ekf_converge_s: float = 2.0  # real SITL: ~10-15 s; short so tests stay fast
    hover_bias_mps2: float = 0.0  # + is down (NED), on top of hover_thrust_error's lift
    disturbance_max_mps2: float = 0.0
    seed: int = 0
    vehicle: QuadModelParams | None = None  # default: QuadModelParams with ground at z = 0
    home_lat_deg: float = 47.397742  # PX4 SITL default home (Zurich)
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0
    commander_period_s: float = 0.02  # Commander runs its checks at 50 Hz
    failsafe_delay_s: float = 0.06  # offboard loss seen → mode change (measured 1.05-1.16 s)
    land_detect_s: float = 1.0  # ground contact → landed: 3 stages of LNDMC_TRIG_TIME / 3
    posctl_no_rc_descent_mps: float = 0.5  # observed in SITL with COM_OBL_RC_ACT = 0
    battery_full_v: float = 16.2
    param_burst: int = 40  # PARAM_VALUEs per step while answering PARAM_REQUEST_LIST
    stream_rates_hz: dict[int, float] = field(default_factory=dict)
    obstacle_rate_hz: float = 20.0
    obstacle_burst_max: int = 50  # STT_OBSTACLEs per step at most; more: spread over the period
    params: dict[str, float] = field(default_factory=dict)
    physics_max_dt_s: float = 0.02
    # EKF estimation error (Gauss-Markov, seeded); 0 = the estimate is the truth
    est_pos_error_std_m: float = 0.0
    est_vel_error_std_mps: float = 0.0
    est_error_tau_s: float = 2.0
    # Vehicle response as PX4 SITL's SIH shows it (docs/fake_px4.md, facts file last section);
    # FakePx4Config.idealised() turns all of these off
    drag_per_s: float = 1.0  # linear drag a −= k·v (SIH: SIH_KDV 1 N/(m/s) on SIH_MASS 1 kg)
    hover_thrust_error: float = 0.025  # estimate 2.5 % high → a = 0 climbs (SIH: 0.5 m in 3 s)
    tilt_lag_s: float = 0.1  # horizontal: attitude loop, fitted to SIH's x step (0 = none)
    # Dead time from the acceleration command to the vehicle, all axes (0 = none). SITL's
    # closed loop with the app fits 0.1-0.2 s (docs/fake_px4.md, "Response delay"); the
    # default stays 0 so that the missions' tuning on this fake is unchanged.
    response_delay_s: float = 0.0
    takeoff_ramp: bool = True  # TakeoffHandling ramp + MPC_TKO_SPEED/MPC_TKO_RAMP_T profile
    land_slowdown: bool = True  # MPC_LAND_ALT1/2 interpolation and MPC_LAND_CRWL below ALT3
    # Extra harmless autopilot traffic (NAMED_VALUE_FLOAT), for the runtime's load benchmark
    traffic_msgs_per_s: float = 0.0

    @classmethod
    def idealised(cls, **overrides: Any) -> FakePx4Config:
        """The vehicle of earlier versions: no drag, no tilt lag, a = 0 sinks 0.25 m/s²,
        takeoff straight at MPC_TKO_SPEED, landing at MPC_LAND_SPEED to the ground."""
        base: dict[str, Any] = {"drag_per_s": 0.0, "hover_thrust_error": 0.0,
                                "hover_bias_mps2": 0.25, "tilt_lag_s": 0.0,
                                "takeoff_ramp": False, "land_slowdown": False}
        return cls(**{**base, **overrides})

    def __post_init__(self) -> None:
        for name in ("drag_per_s", "traffic_msgs_per_s", "tilt_lag_s", "response_delay_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"FakePx4Config.{name} must be finite and ≥ 0, got {v}")
        if not (math.isfinite(self.hover_thrust_error) and abs(self.hover_thrust_error) < 1.0):
            raise ValueError("FakePx4Config.hover_thrust_error must be a fraction in (−1, 1), "
                             f"got {self.hover_thrust_error}")
        if isinstance(self.obstacle_burst_max, bool) or not (
                isinstance(self.obstacle_burst_max, int) and self.obstacle_burst_max >= 1):
            raise ValueError("FakePx4Config.obstacle_burst_max must be an integer ≥ 1, "
                             f"got {self.obstacle_burst_max!r}")


@dataclass(slots=True)
class _Pending:
    at_s: float
    msg: Any


class FakePx4:
    """The fake autopilot. Construct, then alternate :meth:`receive` and :meth:`step`."""

    def __init__(
        self,
        config: FakePx4Config | None = None,
        scenario: Scenario | None = None,
        boot_s: float = 0.0,
        mav: Any = None,
    ) -> None:
        self.cfg = cfg = config or FakePx4Config()
        scenario = scenario or Scenario()
        if mav is None:
            from stt_offboard.link.dialect import load_dialect

            mav = load_dialect().MAVLink(None, cfg.sysid, cfg.compid)
        self._mav = mav
        self._has_stt_obstacle = hasattr(mav, "stt_obstacle_encode")
        self.params = ParamStore({**dict(scenario.params), **cfg.params})
        self.faults = FaultSchedule(scenario.faults)
        self.obstacles = ObstacleScript(scenario.obstacles)
        # ground truth for obstacle tests: the smallest true vehicle-to-ball-surface distance
        # since boot (vehicle as a point), and when it first went negative
        self.truth_min_clearance_m = math.inf
        self.truth_collision_t_s: float | None = None
        self._frozen_pose: tuple[FloatArray, FloatArray] | None = None  # pose_freeze latch
        self._obstacle_expiry: list[tuple[float, frozenset[int]]] = []  # (t_boot, ids)
        self._obstacle_period_s = 1.0 / (scenario.obstacle_rate_hz or cfg.obstacle_rate_hz)
        seed = cfg.seed if scenario.seed is None else scenario.seed
        self.seed = seed
        vp = cfg.vehicle or QuadModelParams(ground_z_m=0.0)
        bias = (0.0, 0.0, cfg.hover_bias_mps2) if vp.bias_mps2 is None else vp.bias_mps2
        if cfg.hover_thrust_error != 0.0:
            # PX4 scales thrust by its hover-thrust estimate: an estimate too high by e gives
            # e·g of unasked-for lift at a = 0 (−z in NED), on top of any other bias.
            bias = (*bias[:-1], bias[-1] - cfg.hover_thrust_error * GRAVITY_MPS2)
        vp = dataclasses.replace(
            vp,
            bias_mps2=bias,
            disturbance=(
                DisturbanceParams(max_norm=cfg.disturbance_max_mps2, seed=seed)
                if cfg.disturbance_max_mps2 > 0.0 else vp.disturbance
            ),
            drag_per_s=cfg.drag_per_s if cfg.drag_per_s > 0.0 else vp.drag_per_s,
        )
        self.vehicle = PointMassQuad(vp)
        self.vehicle.reset((0.0, 0.0, 0.0 if vp.ground_z_m is None else vp.ground_z_m))
        self._loop = PositionVelocityLoop(self._gains())
        self.boot_s = boot_s  # the first boot: fault times count from it
        self._epoch_s = boot_s  # the latest (re)boot: time_boot_ms / time_usec count from it
        self._reboot_boot_s: float | None = None  # rebooting: back (booted) at this time
        self._now_s = boot_s
        self._streams = StreamScheduler(cfg.stream_rates_hz, boot_s)
        self._next_commander_s = boot_s
        self._next_obstacle_s = boot_s
        self._obstacle_cycle_s = boot_s  # start of the current obstacle period
        self._obstacle_slice = 0
        self._traffic_sent = 0
        self._obstacles_announced: set[int] = set()
        # commander state
        self.armed = False
        self.user_mode: Px4Mode = pm.AUTO_LOITER
        self.nav_mode: Px4Mode = pm.AUTO_LOITER
        self.landed_state = MAV_LANDED_STATE_ON_GROUND
        self.rc_present = False
        self._arm_s = 0.0
        self._took_off = False
        self._landed_s: float | None = boot_s
        self._ground_since_s: float | None = None
        self._offboard_unavailable_since_s: float | None = None
        self._hold_ned_m = np.zeros(3)
        self._takeoff_z_m = 0.0
        self._takeoff_start_s = boot_s
        self._takeoff_z0_m = 0.0
        self._tilt_xy_mps2 = np.zeros(2)  # horizontal acceleration after the tilt response
        # (time, command) not yet applied, oldest first: the response_delay_s dead time
        self._delayed: deque[tuple[float, FloatArray]] = deque()
        # UserModeIntention._nav_state_after_disarming: last user mode that allows arming
        self._mode_after_disarm: Px4Mode = pm.AUTO_LOITER
        self._timesync_sent = 0
        self._ping_seq = 0
        self._rtl_phase = "climb"
        self._rtl_z_m = 0.0
        self._low_battery_warned = False
        # offboard
        self._last_setpoint_s: float | None = None
        self._last_setpoint_kind = (False, False, False)  # position, velocity, acceleration
        self.setpoint: TrajectorySetpoint | None = None
        # estimator
        self._yaw_rad = 0.0
        self._est_offset_ned_m = np.zeros(3)
        self._est_pos_err_m = np.zeros(3)
        self._est_vel_err_mps = np.zeros(3)
        self._est_rng = np.random.default_rng(seed + 7919)
        self.reset_counter = 0
        self._last_cmd_ned_mps2 = np.zeros(3)
        # outbound
        self._out: list[_Pending] = []
        self._param_queue: list[str] = []
        self.counters: Counter[str] = Counter()
        self.statustexts: list[str] = []

    # ------------------------------------------------------------------ helpers / state
    def _gains(self, **override: float) -> LoopGains:
        p = self.params
        g = LoopGains(
            xy_p=p.get("MPC_XY_P"), z_p=p.get("MPC_Z_P"), xy_vel_p=p.get("MPC_XY_VEL_P_ACC"),
            z_vel_p=p.get("MPC_Z_VEL_P_ACC"), xy_vel_i=p.get("MPC_XY_VEL_I_ACC"),
            z_vel_i=p.get("MPC_Z_VEL_I_ACC"), xy_vel_max_mps=p.get("MPC_XY_VEL_MAX"),
            z_vel_max_up_mps=p.get("MPC_Z_VEL_MAX_UP"), z_vel_max_dn_mps=p.get("MPC_Z_VEL_MAX_DN"),
        )
        return dataclasses.replace(g, **override) if override else g

    def t_boot_s(self, now_s: float | None = None) -> float:
        return (self._now_s if now_s is None else now_s) - self.boot_s

    def t_wire_s(self) -> float:
        """Seconds since the latest boot: the vehicle's own clock on the wire (time_boot_ms
        restarts near 0 after a ``reboot`` fault; equal to t_boot_s() without one)."""
        return self._now_s - self._epoch_s

    def _fault(self, kind: str) -> bool:
        return self.faults.is_active(kind, self.t_boot_s())

    @property
    def ekf_ready(self) -> bool:
        # 1 µs of slack: t_boot is a difference of loop times, and the convergence instant
        # coincides with the 1 Hz ESTIMATOR_STATUS; float rounding must not move it by a period
        return self.t_wire_s() >= self.cfg.ekf_converge_s - 1e-6

    @property
    def position_valid(self) -> bool:
        return self.ekf_ready and not self._fault("estimator_invalid")

    @property
    def position_ned_m(self) -> FloatArray:
        """The true position (ground truth)."""
        return self.vehicle.position_m

    @property
    def velocity_ned_mps(self) -> FloatArray:
        return self.vehicle.velocity_mps

    @property
    def estimated_position_ned_m(self) -> FloatArray:
        """What the EKF reports: truth + injected position jumps + estimation error."""
        return self.vehicle.position_m + self._est_offset_ned_m + self._est_pos_err_m

    @property
    def estimated_velocity_ned_mps(self) -> FloatArray:
        return self.vehicle.velocity_mps + self._est_vel_err_mps

    def _estimator_error_update(self, dt_s: float) -> None:
        """First-order Gauss-Markov estimation error (correlated, like an EKF's, unlike white
        sensor noise); SIH SITL showed ~0.3 m/s velocity and ~0.5 m altitude error."""
        cfg = self.cfg
        if cfg.est_pos_error_std_m <= 0.0 and cfg.est_vel_error_std_mps <= 0.0:
            return
        a = math.exp(-dt_s / cfg.est_error_tau_s)
        b = math.sqrt(1.0 - a * a)
        self._est_pos_err_m = a * self._est_pos_err_m + b * cfg.est_pos_error_std_m * (
            self._est_rng.standard_normal(3))
        self._est_vel_err_mps = a * self._est_vel_err_mps + b * cfg.est_vel_error_std_mps * (
            self._est_rng.standard_normal(3))

    @property
    def mode(self) -> Px4Mode:
        return self.nav_mode

    def offboard_available(self, now_s: float | None = None) -> bool:
        """offboardCheck.cpp: recent setpoint (COM_OF_LOSS_T) and the estimate it needs."""
        now = self._now_s if now_s is None else now_s
        if self._last_setpoint_s is None:
            return False
        if not now < self._last_setpoint_s + self.params.get("COM_OF_LOSS_T"):
            return False
        pos, vel, _acc = self._last_setpoint_kind
        # position needs local position, velocity needs local velocity; acceleration needs
        # only attitude (always valid here)
        return not ((pos or vel) and not self.position_valid)

    def _battery(self) -> tuple[float, int]:
        for f in self.faults.active("battery_low", self.t_boot_s()):
            return float(f.args["voltage_v"]), int(f.args["remaining_percent"])
        return self.cfg.battery_full_v, 95

    def _battery_low(self) -> bool:
        return self._fault("battery_low")

    def _arming_failure(self) -> str:
        """Empty when PX4's pre-arm checks (and the current mode's requirements) pass."""
        if not self.ekf_ready:
            return "Arming denied: EKF not ready (preflight checks)"
        if self._fault("estimator_invalid"):
            return "Arming denied: local position invalid"
        if self._fault("arming_denied"):
            return "Arming denied: Resolve system health failures first"
        if self._battery_low():
            return "Arming denied: low battery"
        mode = self.nav_mode
        if mode in _PREVENTS_ARMING:
            return f"Arming denied: not possible in {mode.name}"
        if mode == pm.OFFBOARD and not self.offboard_available():
            return "Arming denied: no offboard signal"
        if mode in _MANUAL_MODES and not self.rc_present:
            return "Arming denied: manual control lost"
        if mode == pm.AUTO_MISSION:
            return "Arming denied: no valid mission"
        return ""

    def _text(self, text: str, severity: int = MAV_SEVERITY_INFO) -> None:
        self.statustexts.append(text)
        self._emit(self._mav.statustext_encode(severity, text.encode()[:50]))

    def _emit(self, msg: Any, delay_s: float = 0.0) -> None:
        self._out.append(_Pending(self._now_s + delay_s, msg))

    def _ack(self, cmd: int, result: int, src_sys: int, src_comp: int,
             delay_s: float = 0.0) -> None:
        self.counters[f"ack_{cmd}_{result}"] += 1
        self._emit(self._mav.command_ack_encode(cmd, result, 0, 0, src_sys, src_comp), delay_s)

    # ------------------------------------------------------------------ inbound
    def receive(self, msg: Any, now_s: float) -> None:
        """Handle one decoded inbound message (pymavlink object or MAVLink_bad_data)."""
        self._now_s = max(self._now_s, now_s)
        self.counters["rx_total"] += 1
        get_type = getattr(msg, "get_type", None)
        mtype = get_type() if get_type is not None else "BAD_DATA"  # link.events.BadData
        if mtype == "BAD_DATA":
            self.counters["rx_bad_data"] += 1
            return
        self.counters[f"rx_{mtype}"] += 1
        src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
        if src_sys == self.cfg.sysid and src_comp == self.cfg.compid:
            self.counters["rx_ignored_own_id"] += 1
            return
        handler = getattr(self, f"_on_{mtype.lower()}", None)
        if handler is None:
            self.counters["rx_unhandled"] += 1
            return
        handler(msg, src_sys, src_comp)

    def _on_set_position_target_local_ned(self, msg: Any, _s: int, _c: int) -> None:
        _, _, dcm = tilt_attitude(self._last_cmd_ned_mps2, self._yaw_rad)
        sp, reason = parse_set_position_target_local_ned(
            msg, self.cfg.sysid, self.cfg.compid, dcm, self._yaw_rad
        )
        if sp is None:
            self.counters[f"setpoint_rejected_{reason}"] += 1
            return
        self.counters["setpoint_accepted"] += 1
        self._last_setpoint_s = self._now_s
        self._last_setpoint_kind = (sp.has_position, sp.has_velocity, sp.has_accel)
        if self.nav_mode == pm.OFFBOARD:
            self.setpoint = sp  # trajectory_setpoint is published only in OFFBOARD

    def _on_timesync(self, msg: Any, _s: int, _c: int) -> None:
        # mavlink_timesync.cpp: answer a request (tc1 == 0) with our time in ns
        if int(msg.tc1) == 0:
            now_ns = round(self.t_wire_s() * 1e9)
            self._emit(self._mav.timesync_encode(now_ns, int(msg.ts1)))

    def _on_param_request_read(self, msg: Any, _s: int, _c: int) -> None:
        if int(msg.target_system) not in (0, self.cfg.sysid):
            return
        idx = int(msg.param_index)
        if idx >= 0:
            if idx < len(self.params):
                self._emit_param(self.params.names[idx])
            return
        name = _param_name(msg.param_id)
        if name in self.params:
            self._emit_param(name)
        else:
            self.counters["param_unknown"] += 1

    def _on_param_request_list(self, msg: Any, _s: int, _c: int) -> None:
        if int(msg.target_system) not in (0, self.cfg.sysid):
            return
        self._param_queue = list(self.params.names)

    def _on_param_set(self, msg: Any, _s: int, _c: int) -> None:
        if int(msg.target_system) not in (0, self.cfg.sysid):
            return
        name = _param_name(msg.param_id)
        if name not in self.params:
            self.counters["param_unknown"] += 1
            return
        try:
            self.params.set(name, self.params.from_wire(name, _f(msg.param_value),
                                                        int(msg.param_type)))
        except ParamError as exc:
            self._text(str(exc), MAV_SEVERITY_WARNING)
        self._loop.gains = self._gains()
        self._emit_param(name)  # PX4 echoes the (possibly unchanged) value

    def _emit_param(self, name: str) -> None:
        value, ptype = self.params.wire(name)
        self._emit(self._mav.param_value_encode(
            name.encode(), value, ptype, len(self.params), self.params.index_of(name)
        ))

    def _on_command_int(self, msg: Any, src_sys: int, src_comp: int) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x) * 1e-7,
                  float(msg.y) * 1e-7, msg.z)
        self._command(int(msg.command), [_f(p) for p in params], int(msg.target_system),
                      int(msg.target_component), src_sys, src_comp)

    def _on_command_long(self, msg: Any, src_sys: int, src_comp: int) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                  msg.param7)
        self._command(int(msg.command), [_f(p) for p in params], int(msg.target_system),
                      int(msg.target_component), src_sys, src_comp)

    # ------------------------------------------------------------------ commands
    def _command(self, cmd: int, p: list[float], tsys: int, tcomp: int, ssys: int,
                 scomp: int) -> None:
        if tsys not in (0, self.cfg.sysid) or tcomp not in (0, self.cfg.compid):
            self.counters["cmd_not_for_us"] += 1
            return
        self.counters[f"cmd_{cmd}"] += 1
        if self._refused(cmd, p):
            self.counters["cmd_refused"] += 1
            if cmd == MAV_CMD_DO_SET_MODE:  # the MAVLink receiver's ACK comes first, as ever
                self._ack(cmd, MAV_RESULT_ACCEPTED, ssys, scomp)
            self._ack(cmd, MAV_RESULT_DENIED, ssys, scomp,
                      delay_s=0.004 if cmd == MAV_CMD_DO_SET_MODE else 0.0)
            return
        if cmd == MAV_CMD_DO_SET_MODE:
            self._cmd_set_mode(p, ssys, scomp)
        elif cmd == MAV_CMD_COMPONENT_ARM_DISARM:
            self._ack(cmd, self._cmd_arm(p), ssys, scomp)
        elif cmd == MAV_CMD_NAV_TAKEOFF:
            self._ack(cmd, self._cmd_takeoff(p), ssys, scomp)
        elif cmd == MAV_CMD_NAV_LAND:
            ok = self._request_mode(pm.AUTO_LAND)
            if ok:
                self._text("Landing at current position")
            self._ack(cmd, MAV_RESULT_ACCEPTED if ok else MAV_RESULT_TEMPORARILY_REJECTED,
                      ssys, scomp)
        elif cmd == MAV_CMD_NAV_RETURN_TO_LAUNCH:
            ok = self._request_mode(pm.AUTO_RTL)
            self._ack(cmd, MAV_RESULT_ACCEPTED if ok else MAV_RESULT_TEMPORARILY_REJECTED,
                      ssys, scomp)
        elif cmd == MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id = p[0]
            ok = math.isfinite(msg_id) and self._streams.set_message_interval(
                int(msg_id), p[1], self._now_s)
            self._ack(cmd, MAV_RESULT_ACCEPTED if ok else MAV_RESULT_FAILED, ssys, scomp)
        elif cmd == MAV_CMD_REQUEST_MESSAGE:
            m = self._build(int(p[0])) if math.isfinite(p[0]) else None
            self._ack(cmd, MAV_RESULT_ACCEPTED if m is not None else MAV_RESULT_FAILED, ssys,
                      scomp)
            if m is not None:
                self._emit(m)
        elif cmd == MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(cmd, MAV_RESULT_ACCEPTED, ssys, scomp)
            self._emit(self._autopilot_version())
        elif cmd == MAV_CMD_GET_HOME_POSITION:
            m = self._build(HOME_POSITION)
            self._ack(cmd, MAV_RESULT_ACCEPTED if m is not None else MAV_RESULT_FAILED, ssys,
                      scomp)
            if m is not None:
                self._emit(m)
        else:
            self._ack(cmd, MAV_RESULT_UNSUPPORTED, ssys, scomp)

    def _refused(self, cmd: int, p: list[float]) -> bool:
        """A ``command_refused`` fault covers this command: arm → ARM_DISARM(1), takeoff →
        NAV_TAKEOFF, land → NAV_LAND or DO_SET_MODE AUTO.LAND, rtl → NAV_RETURN_TO_LAUNCH or
        DO_SET_MODE AUTO.RTL, hold → DO_SET_MODE AUTO.LOITER, offboard → DO_SET_MODE OFFBOARD."""
        names = {str(f.args["command"]) for f in self.faults.active("command_refused",
                                                                     self.t_boot_s())}
        if not names:
            return False
        mode = _desired_mode(_u8(p[0]), _u8(p[1]), _u8(p[2]))[0] if (
            cmd == MAV_CMD_DO_SET_MODE) else None
        return any((
            "arm" in names and cmd == MAV_CMD_COMPONENT_ARM_DISARM and p[0] == 1.0,
            "takeoff" in names and cmd == MAV_CMD_NAV_TAKEOFF,
            "land" in names and (cmd == MAV_CMD_NAV_LAND or mode == pm.AUTO_LAND),
            "rtl" in names and (cmd == MAV_CMD_NAV_RETURN_TO_LAUNCH or mode == pm.AUTO_RTL),
            "hold" in names and mode == pm.AUTO_LOITER,
            "offboard" in names and mode == pm.OFFBOARD,
        ))

    def _cmd_set_mode(self, p: list[float], ssys: int, scomp: int) -> None:
        # The MAVLink receiver ACKs first (always ACCEPTED), Commander answers a few ms later
        # (observed on v1.16 SITL; see the facts file).
        self._ack(MAV_CMD_DO_SET_MODE, MAV_RESULT_ACCEPTED, ssys, scomp)
        mode, known = _desired_mode(_u8(p[0]), _u8(p[1]), _u8(p[2]))
        if not known:
            result = MAV_RESULT_TEMPORARILY_REJECTED  # "Unsupported auto mode"
        elif mode is None:
            result = MAV_RESULT_ACCEPTED  # Commander: no desired nav state → nothing changes
        else:
            result = MAV_RESULT_ACCEPTED if self._request_mode(mode) else (
                MAV_RESULT_TEMPORARILY_REJECTED)
        self._ack(MAV_CMD_DO_SET_MODE, result, ssys, scomp, delay_s=0.004)

    def _mode_can_run(self, mode: Px4Mode) -> bool:
        """Mode requirements (ModeUtil/mode_requirements.cpp) checked when armed."""
        if mode == pm.AUTO_LAND:
            return True  # Land (Descend without position) is always available
        if mode == pm.OFFBOARD:
            return self.offboard_available() and not self._fault("offboard_denied")
        if mode in _MANUAL_MODES and not self.rc_present:
            return False
        if mode == pm.AUTO_MISSION:
            return False  # the fake has no mission: auto_mission_missing
        return not (mode in _NEEDS_POSITION and not self.position_valid)

    def _request_mode(self, mode: Px4Mode) -> bool:
        """UserModeIntention::change: free while disarmed, requirements checked when armed."""
        if self.nav_mode == TERMINATION:
            return False  # never out of termination
        if mode == pm.OFFBOARD and self._fault("offboard_denied"):
            self._text("Switching to Offboard is currently not possible", MAV_SEVERITY_CRITICAL)
            return False
        if self.armed and not self._mode_can_run(mode):
            self._text(f"Switching to {mode.name} is currently not possible",
                       MAV_SEVERITY_CRITICAL)
            return False
        self._intend(mode)
        if mode == pm.AUTO_TAKEOFF:
            self._hold_ned_m = self.estimated_position_ned_m
            self._start_takeoff(self._hold_ned_m[2] - self.params.get("MIS_TAKEOFF_ALT"))
        self._update_nav_mode()
        return True

    def _intend(self, mode: Px4Mode) -> None:
        """UserModeIntention::change: the user's mode, and the one shown again after disarm
        (``_nav_state_after_disarming``: not a mode that prevents arming, except TERMINATION)."""
        self.user_mode = mode
        if mode not in _PREVENTS_ARMING or mode == TERMINATION:
            self._mode_after_disarm = mode

    def _start_takeoff(self, target_z_m: float) -> None:
        self._takeoff_z_m = target_z_m
        self._takeoff_start_s = self._now_s
        self._takeoff_z0_m = float(self.estimated_position_ned_m[2])

    def _cmd_arm(self, p: list[float]) -> int:
        # Commander.cpp: lroundf(param1) must be 0 or 1; forced when lroundf(param2) == 21196
        action = float(round(p[0])) if math.isfinite(p[0]) else math.nan
        forced = math.isfinite(p[1]) and round(p[1]) == FORCE_MAGIC
        if action == 1.0:
            if self.armed:
                return MAV_RESULT_ACCEPTED
            reason = self._arming_failure()  # a forced arm over MAVLink still runs preflight
            if reason:
                self._text(reason, MAV_SEVERITY_CRITICAL)
                return MAV_RESULT_TEMPORARILY_REJECTED
            self._arm()
            return MAV_RESULT_ACCEPTED
        if action == 0.0:
            if not self.armed:
                return MAV_RESULT_ACCEPTED
            if self.landed_state != MAV_LANDED_STATE_ON_GROUND and not forced:
                self._text("Disarming denied: not landed", MAV_SEVERITY_CRITICAL)
                return MAV_RESULT_TEMPORARILY_REJECTED
            self._disarm("Disarmed by external command")
            return MAV_RESULT_ACCEPTED
        self._text(f"Unsupported ARM_DISARM param: {p[0]:.3f}", MAV_SEVERITY_CRITICAL)
        return MAV_RESULT_UNSUPPORTED

    def _cmd_takeoff(self, p: list[float]) -> int:
        if not self.position_valid:
            self._text("Takeoff denied: no valid position", MAV_SEVERITY_CRITICAL)
            return MAV_RESULT_TEMPORARILY_REJECTED
        # navigator/takeoff.cpp: param7 is AMSL; never below current + MIS_TAKEOFF_ALT
        height = float(-self.estimated_position_ned_m[2])
        min_rel = height + self.params.get("MIS_TAKEOFF_ALT")
        alt_amsl = p[6]
        if math.isfinite(alt_amsl) and alt_amsl - self.cfg.home_alt_m >= min_rel:
            target_rel = alt_amsl - self.cfg.home_alt_m
        else:
            target_rel = min_rel
            self._text(f"Using minimum takeoff altitude: {target_rel:.2f} m")
        self._hold_ned_m = self.estimated_position_ned_m
        self._intend(pm.AUTO_TAKEOFF)
        self._update_nav_mode()
        self._start_takeoff(-target_rel)
        return MAV_RESULT_ACCEPTED

    def _arm(self) -> None:
        self.armed = True
        self._arm_s = self._now_s
        self._took_off = False
        self._loop.reset()
        self._hold_ned_m = self.estimated_position_ned_m
        self._text("Armed by external command")
        self._update_nav_mode()

    def _disarm(self, why: str) -> None:
        self.armed = False
        self.setpoint = None
        self._text(why)
        # Commander: UserModeIntention::onDisarm → the last mode the user chose that allows
        # arming (SITL: OFFBOARD again after NAV_LAND from OFFBOARD)
        self.user_mode = self._mode_after_disarm
        self._update_nav_mode()

    # ------------------------------------------------------------------ commander
    def _offboard_loss_fallback(self) -> Px4Mode:
        """failsafe.cpp fromOffboardLossActParam: COM_OBL_RC_ACT → fallback mode."""
        act = self.params.get_int("COM_OBL_RC_ACT")
        return {
            0: pm.POSCTL, 1: pm.ALTCTL, 2: pm.STABILIZED, 3: pm.AUTO_RTL, 4: pm.AUTO_LAND,
            5: pm.AUTO_LOITER, 6: TERMINATION, 7: TERMINATION,
        }.get(act, pm.POSCTL)

    def _resolve_nav_mode(self) -> Px4Mode:
        """The mode the vehicle is really in: the intended one unless a fallback applies."""
        want = self.user_mode
        if not self.armed:
            return want  # failsafes act only while armed
        if want == pm.OFFBOARD:
            if self.offboard_available():
                self._offboard_unavailable_since_s = None
            else:
                if self._offboard_unavailable_since_s is None:
                    self._offboard_unavailable_since_s = self._now_s
                if self._now_s - self._offboard_unavailable_since_s >= self.cfg.failsafe_delay_s:
                    want = self._offboard_loss_fallback()
                elif self.nav_mode == pm.OFFBOARD:
                    want = pm.OFFBOARD
                else:
                    want = self.nav_mode
        if want in _NEEDS_POSITION and not self.position_valid:
            want = pm.AUTO_LAND  # PX4 shows Descend as AUTO.LAND
        if want == pm.OFFBOARD and self._last_setpoint_kind[0:2] != (False, False) and (
                not self.position_valid):
            want = pm.AUTO_LAND
        if self._battery_low():
            act = self.params.get_int("COM_LOW_BAT_ACT")
            if act in (2, 3):
                want = pm.AUTO_LAND
            elif act == 1 and want != pm.AUTO_LAND:
                want = pm.AUTO_RTL
        return want

    def _update_nav_mode(self) -> None:
        new = self._resolve_nav_mode()
        if new == self.nav_mode:
            return
        old, self.nav_mode = self.nav_mode, new
        self.counters[f"mode_{new.name}"] += 1
        pos = self.estimated_position_ned_m
        if new in (pm.AUTO_LOITER, pm.POSCTL, pm.ALTCTL, pm.STABILIZED, pm.AUTO_LAND):
            self._hold_ned_m = pos
        if new == pm.AUTO_RTL:
            self._rtl_phase = "climb"
            self._rtl_z_m = min(pos[2], -self.params.get("RTL_RETURN_ALT"))
        if new == pm.OFFBOARD:
            self.setpoint = None  # wait for the next setpoint, as trajectory_setpoint would
        if new == TERMINATION and self.armed:
            self._disarm("Flight termination")
        if self.armed and old != new:
            self._text(f"Mode {new.name}" + (" (failsafe)" if new != self.user_mode else ""))

    def _commander_tick(self) -> None:
        t = self.t_boot_s()
        for f in self.faults.due_one_shots(t):
            self._apply_one_shot(f)
        for end, ids in [e for e in self._obstacle_expiry if t >= e[0]]:
            self._obstacle_expiry.remove((end, ids))
            self.obstacles = ObstacleScript(
                [o for o in self.obstacles.obstacles if o.obstacle_id not in ids])
        if self._reboot_boot_s is not None and self._now_s >= self._reboot_boot_s - 1e-9:
            self._boot_again()
        if self._battery_low() and not self._low_battery_warned:
            self._low_battery_warned = True
            self._text("Low battery level! Return advised", MAV_SEVERITY_WARNING)
        self._update_nav_mode()

    def _apply_one_shot(self, f: Fault) -> None:
        self.counters[f"fault_{f.kind}"] += 1
        if f.kind == "reboot":
            self._reboot(float(f.args["down_s"]))
        elif f.kind == "position_jump":
            self._est_offset_ned_m = self._est_offset_ned_m + np.asarray(f.args["offset_m"])
            self.reset_counter = (self.reset_counter + 1) % 256
            self._hold_ned_m = self._hold_ned_m + np.asarray(f.args["offset_m"])
        elif f.kind in ("obstacle_appear", "obstacle_fast", "obstacle_burst"):
            new = self._fault_obstacles(f)
            self._add_obstacles(new)
            if f.duration_s is not None:  # they vanish (are no longer published) after it
                self._obstacle_expiry.append((f.at_s + f.duration_s,
                                              frozenset(o.obstacle_id for o in new)))
        elif f.kind == "pilot_mode_change":
            # RC override out of OFFBOARD: a pilot flips the mode switch to Position
            self.rc_present = True
            self._intend(pm.POSCTL)
            self._text("Pilot took over: Position mode", MAV_SEVERITY_WARNING)
            self._update_nav_mode()

    def _fault_obstacles(self, f: Fault) -> list[ScenarioObstacle]:
        """The balls an obstacle fault adds now (constant velocity, laws in boot time)."""
        t = self.t_boot_s()
        a = f.args
        pos, vel = self.position_ned_m.copy(), self.velocity_ned_mps.copy()
        speed = float(np.linalg.norm(vel))
        heading = vel / speed if speed > 0.1 else np.array([1.0, 0.0, 0.0])

        def ball(oid: int, centre: FloatArray, v: FloatArray, radius: float) -> ScenarioObstacle:
            start = centre - v * t  # ConstantVelocity is start + v·t, t since boot
            return ScenarioObstacle(oid, ObstacleSpec(
                ConstantVelocity(tuple(map(float, start)), tuple(map(float, v))), radius))

        if f.kind == "obstacle_appear":
            return [ball(a["obstacle_id"], pos + a["ahead_m"] * heading, np.zeros(3),
                         a["radius_m"])]
        if f.kind == "obstacle_fast":
            # off the heading by offset_deg, turned in the horizontal plane
            ang = math.radians(a["offset_deg"])
            c, s_ = math.cos(ang), math.sin(ang)
            vxy = float(np.hypot(vel[0], vel[1]))
            hx, hy = (vel[0] / vxy, vel[1] / vxy) if vxy > 0.1 else (1.0, 0.0)
            side = np.array([c * hx - s_ * hy, s_ * hx + c * hy, 0.0])  # horizontal
            # aimed at where the vehicle will be, at its present velocity, when the ball
            # gets there (distance_m / speed_mps from now)
            meet = pos + vel * (a["distance_m"] / a["speed_mps"])
            return [ball(a["obstacle_id"], meet + a["distance_m"] * side,
                         -a["speed_mps"] * side, a["radius_m"])]
        rng = np.random.default_rng(a["seed"])
        lo, hi = np.asarray(a["box_min_m"]), np.asarray(a["box_max_m"])
        centres = rng.uniform(lo, hi, size=(a["count"], 3))
        return [ball(a["first_id"] + i, centres[i], np.zeros(3), a["radius_m"])
                for i in range(a["count"])]

    def _add_obstacles(self, new: list[ScenarioObstacle]) -> None:
        taken = {o.obstacle_id for o in self.obstacles.obstacles}
        clash = sorted(taken & {o.obstacle_id for o in new})
        if clash:
            raise ValueError(f"obstacle fault: ids {clash[:5]} already in the scenario")
        self.obstacles = ObstacleScript([*self.obstacles.obstacles, *new])
        self.counters["obstacles_added"] += len(new)

    def _truth_clearance(self) -> None:
        """Track the true clearance (vehicle point to every ball's surface) for tests."""
        s = self.obstacles.at(self.t_boot_s())
        gap = float(np.min(np.linalg.norm(s.centres_m - self.vehicle.position_m, axis=1)
                           - s.radii_m))
        if gap < self.truth_min_clearance_m:
            self.truth_min_clearance_m = gap
        if gap < 0.0 and self.truth_collision_t_s is None:
            self.truth_collision_t_s = self._now_s

    def _reboot(self, down_s: float) -> None:
        """PX4 reboots (watchdog, brown-out): the motors stop at once. A reboot in the air is
        a crash: the vehicle is put on the ground below where it was, at rest; nothing queued
        goes out (the server also cuts the link for down_s, faults.link_effects)."""
        x, y, _z = self.vehicle.position_m
        ground = self.vehicle.params.ground_z_m
        self.vehicle.reset((float(x), float(y), 0.0 if ground is None else float(ground)))
        self.armed = False
        self.setpoint = None
        self._out = []
        self._param_queue = []
        self._reboot_boot_s = self._now_s + down_s

    def _boot_again(self) -> None:
        """The end of a reboot: a freshly booted PX4 where the vehicle lies. New boot time
        (time_boot_ms near 0), default streams, EKF converging again (``ekf_converge_s``),
        reset counter 0, disarmed in the default mode, landed, no offboard signal. Parameters
        persist (PX4 saves them); the fake keeps its local origin (PX4 would put a new one at
        the boot position, from the same GPS home)."""
        now = self._now_s
        self._reboot_boot_s = None
        self._epoch_s = now
        self.counters["reboots"] += 1
        self._streams = StreamScheduler(self.cfg.stream_rates_hz, now)
        self._next_obstacle_s = self._obstacle_cycle_s = now
        self._obstacle_slice = 0
        self._obstacles_announced = set()
        self.armed = False
        self.user_mode = self.nav_mode = self._mode_after_disarm = pm.AUTO_LOITER
        self.landed_state = MAV_LANDED_STATE_ON_GROUND
        self._took_off = False
        self._landed_s = now
        self._ground_since_s = None
        self._last_setpoint_s = None
        self._last_setpoint_kind = (False, False, False)
        self._offboard_unavailable_since_s = None
        self.reset_counter = 0
        self._loop.reset()
        self._tilt_xy_mps2 = np.zeros(2)
        self._delayed.clear()
        self._last_cmd_ned_mps2 = np.zeros(3)
        self._low_battery_warned = False
        self._hold_ned_m = self.estimated_position_ned_m

    # ------------------------------------------------------------------ vehicle control
    def _control(self, dt_s: float) -> FloatArray:
        """Acceleration command for the vehicle from the current nav mode."""
        veh = self.vehicle
        pos, vel = self.estimated_position_ned_m, self.estimated_velocity_ned_mps
        nan3 = np.full(3, math.nan)
        if not self.armed:
            return np.array([0.0, 0.0, GRAVITY_MPS2])  # motors off: no thrust at all
        mode = self.nav_mode
        on_ground = self.landed_state == MAV_LANDED_STATE_ON_GROUND
        # spinning at idle, pressed onto the ground by 1 m/s² whatever the hover-thrust bias
        bias_z = float(veh.params.bias_mps2[2]) if veh.params.bias_mps2 is not None else 0.0
        idle = np.array([0.0, 0.0, 1.0 - min(0.0, bias_z)])
        if mode == pm.OFFBOARD:
            sp = self.setpoint
            if sp is None:
                return idle if on_ground else self._loop.update(
                    pos, vel, self._hold_ned_m, nan3, nan3, dt_s)
            if sp.has_accel and not (sp.has_position or sp.has_velocity):
                return np.where(np.isfinite(sp.accel_ned_mps2), sp.accel_ned_mps2, 0.0)
            return self._loop.update(pos, vel, sp.position_ned_m, sp.velocity_ned_mps,
                                     sp.accel_ned_mps2, dt_s)
        if mode == pm.AUTO_TAKEOFF:
            if self._fault("takeoff_stall"):  # weak motors: hangs ~0.3 m up, never done
                stall = np.array([self._hold_ned_m[0], self._hold_ned_m[1],
                                  max(self._takeoff_z_m, self._takeoff_z0_m - 0.3)])
                return self._loop.update(pos, vel, stall, nan3, nan3, dt_s)
            if on_ground and self._takeoff_z_m >= pos[2] - 0.1:
                return idle
            hold = np.array([self._hold_ned_m[0], self._hold_ned_m[1], self._takeoff_z_m])
            done = True
            if self.cfg.takeoff_ramp:
                z_ref, vz_ref, az_ref, done = self._takeoff_reference()
                if on_ground and vz_ref == 0.0 and not done:
                    return idle  # TakeoffHandling: spool-up and thrust ramp, still on the ground
                sp = np.array([hold[0], hold[1], z_ref])
                cmd = self._loop.update(pos, vel, sp, np.array([math.nan, math.nan, vz_ref]),
                                        np.array([math.nan, math.nan, az_ref]), dt_s)
            else:
                self._loop.gains = self._gains(
                    z_vel_max_up_mps=self.params.get("MPC_TKO_SPEED"))
                cmd = self._loop.update(pos, vel, hold, nan3, nan3, dt_s)
                self._loop.gains = self._gains()
            if done and abs(pos[2] - self._takeoff_z_m) < 0.15 and abs(vel[2]) < 0.3:
                self._intend(pm.AUTO_LOITER)  # navigator: takeoff done → Hold
                self._hold_ned_m = hold
                self._update_nav_mode()
                self._hold_ned_m = hold
            return cmd
        if on_ground:
            return idle
        if mode == pm.AUTO_LAND:
            land_speed = self._land_speed_mps(pos)
            xy = self._hold_ned_m if self.position_valid else nan3
            return self._loop.update(pos, vel, np.array([xy[0], xy[1], math.nan]),
                                     np.array([math.nan, math.nan, land_speed]), nan3, dt_s)
        if mode in _MANUAL_MODES and not self.rc_present:
            # no sticks, no RC: PX4 v1.16 SITL was seen descending, landing and disarming
            xy = self._hold_ned_m
            return self._loop.update(
                pos, vel, np.array([xy[0], xy[1], math.nan]),
                np.array([math.nan, math.nan, self.cfg.posctl_no_rc_descent_mps]), nan3, dt_s)
        if mode == pm.AUTO_RTL:
            return self._rtl(pos, vel, dt_s)
        return self._loop.update(pos, vel, self._hold_ned_m, nan3, nan3, dt_s)

    def _takeoff_reference(self) -> tuple[float, float, float, bool]:
        """Vertical reference (z, v_z, a_z NED, finished) of PX4's auto takeoff.

        mc_pos_control/Takeoff/Takeoff.cpp ramps the upward velocity limit from
        −g/MPC_Z_VEL_P_ACC to MPC_TKO_SPEED over MPC_TKO_RAMP_T, and
        MulticopterPositionControl.cpp limits the vertical acceleration to
        MPC_TKO_SPEED / MPC_TKO_RAMP_T meanwhile. SITL (SIH) left the ground 3.0-3.5 s after
        NAV_TAKEOFF, i.e. once the ramp was through, then climbed on that acceleration: here
        the climb starts at MPC_TKO_RAMP_T and follows a trapezoid (a = MPC_TKO_SPEED /
        MPC_TKO_RAMP_T, v ≤ MPC_TKO_SPEED) to the target.
        """
        ramp_s = self.params.get("MPC_TKO_RAMP_T")
        v_max = self.params.get("MPC_TKO_SPEED")
        a_max = v_max / ramp_s if ramp_s > 0.0 else self.params.get("MPC_ACC_UP_MAX")
        dist = max(0.0, self._takeoff_z0_m - self._takeoff_z_m)
        t = self._now_s - self._takeoff_start_s - ramp_s
        if t <= 0.0:
            return self._takeoff_z0_m, 0.0, 0.0, dist == 0.0
        s, v, a, done = _trapezoid(t, dist, a_max, v_max)
        return self._takeoff_z0_m - s, -v, -a, done

    def _land_speed_mps(self, pos: FloatArray) -> float:
        """FlightTaskAuto::_prepareLandSetpoints: MPC_LAND_SPEED below MPC_LAND_ALT2,
        interpolated up to MPC_Z_VEL_MAX_DN at MPC_LAND_ALT1, MPC_LAND_CRWL below MPC_LAND_ALT3
        (SIH has a range sensor; here the height above the fake's ground, z = 0)."""
        p = self.params
        speed = p.get("MPC_LAND_SPEED")
        if not self.cfg.land_slowdown:
            return speed
        h = float(-pos[2])
        alt1, alt2 = p.get("MPC_LAND_ALT1"), p.get("MPC_LAND_ALT2")
        if h > alt2:
            fast = p.get("MPC_Z_VEL_MAX_DN")
            frac = 1.0 if alt1 <= alt2 else min(1.0, (h - alt2) / (alt1 - alt2))
            speed += frac * (fast - speed)
        if h <= p.get("MPC_LAND_ALT3"):
            speed = p.get("MPC_LAND_CRWL")
        return speed

    def _rtl(self, pos: FloatArray, vel: FloatArray, dt_s: float) -> FloatArray:
        nan3 = np.full(3, math.nan)
        home = np.zeros(3)
        if self._rtl_phase == "climb":
            sp = np.array([self._hold_ned_m[0], self._hold_ned_m[1], self._rtl_z_m])
            if abs(pos[2] - self._rtl_z_m) < 0.3:
                self._rtl_phase = "return"
        elif self._rtl_phase == "return":
            sp = np.array([home[0], home[1], self._rtl_z_m])
            if math.hypot(pos[0] - home[0], pos[1] - home[1]) < 0.3:
                self._rtl_phase = "land"
                self._hold_ned_m = np.array([home[0], home[1], pos[2]])
        if self._rtl_phase == "land":
            return self._loop.update(
                pos, vel, np.array([home[0], home[1], math.nan]),
                np.array([math.nan, math.nan, self._land_speed_mps(pos)]), nan3, dt_s)
        self._loop.gains = self._gains(xy_vel_max_mps=self.params.get("MPC_XY_CRUISE"))
        cmd = self._loop.update(pos, vel, sp, nan3, nan3, dt_s)
        self._loop.gains = self._gains()
        return cmd

    def _land_detector(self) -> None:
        """land_detector/MulticopterLandDetector.cpp reduced: contact + low thrust for a while."""
        veh = self.vehicle
        now = self._now_s
        if not self.armed:
            self.landed_state = (MAV_LANDED_STATE_ON_GROUND if veh.on_ground
                                 else MAV_LANDED_STATE_IN_AIR)
            self._ground_since_s = None
            return
        if self.landed_state == MAV_LANDED_STATE_ON_GROUND:
            if not veh.on_ground and -veh.position_m[2] > 0.05:
                self.landed_state = (MAV_LANDED_STATE_TAKEOFF if self.nav_mode == pm.AUTO_TAKEOFF
                                     else MAV_LANDED_STATE_IN_AIR)
                self._took_off = True
                self._landed_s = None
                self._ground_since_s = None
            else:
                if self._landed_s is None:
                    self._landed_s = now
                if self._took_off:
                    limit = self.params.get("COM_DISARM_LAND")
                    if limit > 0.0 and now - self._landed_s >= limit:
                        self._disarm("Disarmed by landing")
                else:
                    limit = self.params.get("COM_DISARM_PRFLT")
                    if limit > 0.0 and now - self._arm_s >= limit:
                        self._disarm("Disarmed by auto preflight disarming")
            return
        # airborne states
        if self.landed_state == MAV_LANDED_STATE_TAKEOFF and self.nav_mode != pm.AUTO_TAKEOFF:
            self.landed_state = MAV_LANDED_STATE_IN_AIR
        descending = self.nav_mode == pm.AUTO_LAND or (
            self.nav_mode == pm.AUTO_RTL and self._rtl_phase == "land")
        if self.landed_state == MAV_LANDED_STATE_IN_AIR and descending:
            self.landed_state = MAV_LANDED_STATE_LANDING
        elif self.landed_state == MAV_LANDED_STATE_LANDING and not descending:
            self.landed_state = MAV_LANDED_STATE_IN_AIR
        if veh.on_ground and self._last_cmd_ned_mps2[2] > -1.0:
            if self._ground_since_s is None:
                self._ground_since_s = now
            if now - self._ground_since_s >= self.cfg.land_detect_s:
                self.landed_state = MAV_LANDED_STATE_ON_GROUND
                self._landed_s = now
                self._text("Landing detected")
        else:
            self._ground_since_s = None

    # ------------------------------------------------------------------ stepping
    def step(self, now_s: float) -> list[Any]:
        """Advance to ``now_s``; returns outbound messages due by then, in order."""
        if now_s > self._now_s:
            t = self._now_s
            while t < now_s - 1e-12:
                dt = min(self.cfg.physics_max_dt_s, now_s - t)
                self._now_s = t
                if self._now_s >= self._next_commander_s:
                    self._commander_tick()
                    self._next_commander_s = self._now_s + self.cfg.commander_period_s
                cmd = self._control(dt)
                if not np.all(np.isfinite(cmd)):  # never feed NaN to the model
                    self.counters["nonfinite_command"] += 1
                    cmd = np.zeros(3)
                cmd = self._tilt_response(self._dead_time(cmd), dt)
                self._last_cmd_ned_mps2 = cmd
                self.vehicle.step(cmd, dt)
                t += dt
                self._now_s = t
                self._land_detector()
                self._yaw_update(dt)
                self._estimator_error_update(dt)
        self._now_s = max(self._now_s, now_s)
        if self._now_s >= self._next_commander_s:
            self._commander_tick()
            self._next_commander_s = self._now_s + self.cfg.commander_period_s
        if len(self.obstacles) and self.armed:
            self._truth_clearance()
        self._telemetry()
        due = [p for p in self._out if p.at_s <= self._now_s + 1e-9]
        self._out = [p for p in self._out if p.at_s > self._now_s + 1e-9]
        return [p.msg for p in due]

    def _dead_time(self, cmd: FloatArray) -> FloatArray:
        """The command of ``response_delay_s`` ago (the newest one at least that old; until
        one is, the oldest): PX4's setpoint-to-thrust pipeline and its estimator's latency,
        which SITL shows as a dead time that a first-order lag does not model."""
        delay = self.cfg.response_delay_s
        if delay <= 0.0:
            return cmd
        q = self._delayed
        q.append((self._now_s, cmd))
        due = self._now_s - delay + 1e-9
        while len(q) > 1 and q[1][0] <= due:
            q.popleft()
        return q[0][1]

    def _tilt_response(self, cmd: FloatArray, dt_s: float) -> FloatArray:
        """Horizontal acceleration reaches the vehicle through the attitude loop (it must tilt
        first): a first-order lag ``tilt_lag_s`` on x/y, exact for a command held over dt.
        Vertical thrust is the vehicle's own lag (SIH_T_TAU 0.05 s). Fitted to SIH's velocity
        curve for +1 m/s² north (0.1-0.15 s fit equally; velocity flat for ~0.2 s)."""
        tau = self.cfg.tilt_lag_s
        if tau <= 0.0:
            return cmd
        alpha = -math.expm1(-dt_s / tau)
        self._tilt_xy_mps2 = self._tilt_xy_mps2 + alpha * (cmd[:2] - self._tilt_xy_mps2)
        return np.array([self._tilt_xy_mps2[0], self._tilt_xy_mps2[1], cmd[2]])

    def _yaw_update(self, dt_s: float) -> None:
        sp = self.setpoint if self.nav_mode == pm.OFFBOARD else None
        if sp is None:
            return
        if math.isfinite(sp.yaw_rad):
            err = math.remainder(sp.yaw_rad - self._yaw_rad, 2.0 * math.pi)
            self._yaw_rad += max(-dt_s * 1.0, min(dt_s * 1.0, err))  # MPC_YAWRAUTO_MAX-ish
        elif math.isfinite(sp.yaw_rate_radps):
            self._yaw_rad += dt_s * max(-1.0, min(1.0, sp.yaw_rate_radps))
        self._yaw_rad = math.remainder(self._yaw_rad, 2.0 * math.pi)

    def _telemetry(self) -> None:
        now = self._now_s
        for _ in range(min(self.cfg.param_burst, len(self._param_queue))):
            self._emit_param(self._param_queue.pop(0))
        for msg_id in self._streams.due(now):
            m = self._build(msg_id, streaming=True)
            if m is not None:
                self._emit(m)
        if len(self.obstacles) and self._has_stt_obstacle and now >= self._next_obstacle_s:
            # A large set goes out in slices of at most obstacle_burst_max messages, spread
            # evenly over the period (a perception process streams; 1,000 datagrams in one
            # step would stall this loop and every other stream with it)
            n_slices = max(1, math.ceil(len(self.obstacles) / self.cfg.obstacle_burst_max))
            k = self._obstacle_slice
            self._obstacle_slice = (k + 1) % n_slices
            if self._obstacle_slice == 0:
                self._obstacle_cycle_s += self._obstacle_period_s
                if self._obstacle_cycle_s < now - self._obstacle_period_s:  # after a stall
                    self._obstacle_cycle_s = now
            self._next_obstacle_s = (self._obstacle_cycle_s + self._obstacle_period_s
                                     * self._obstacle_slice / n_slices)
            if self._fault("obstacle_stream_stop"):  # the obstacle source went silent
                self.counters["obstacle_reports_suppressed"] += 1
            else:
                self._emit_obstacles(k, n_slices)
        if self.cfg.traffic_msgs_per_s > 0.0:
            self._emit_traffic()

    def _emit_traffic(self) -> None:
        """Filler NAMED_VALUE_FLOATs at ``traffic_msgs_per_s`` since boot (no burst limit: a
        benchmark wants the rate, and the stepping task calls this at 250 Hz)."""
        due = math.floor(self.t_boot_s() * self.cfg.traffic_msgs_per_s) - self._traffic_sent
        ms = int(self.t_wire_s() * 1000) & 0xFFFFFFFF
        for _ in range(max(0, due)):
            self._traffic_sent += 1
            self._emit(self._mav.named_value_float_encode(ms, b"traffic",
                                                          float(self._traffic_sent)))
        if due > 0:
            self.counters["tx_traffic"] += due

    def _emit_obstacles(self, slice_index: int = 0, n_slices: int = 1) -> None:
        t = self.t_boot_s()
        s = self.obstacles.at(t)
        lo = s.count * slice_index // n_slices
        hi = s.count * (slice_index + 1) // n_slices
        for j in range(lo, hi):
            oid = int(s.ids[j])
            action = (STT_OBSTACLE_ACTION_UPDATE if oid in self._obstacles_announced
                      else STT_OBSTACLE_ACTION_ADD)
            self._obstacles_announced.add(oid)
            p, v = s.centres_m[j], s.velocities_mps[j]
            self._emit(self._mav.stt_obstacle_encode(
                int(t * 1e6), float(p[0]), float(p[1]), float(p[2]), float(v[0]), float(v[1]),
                float(v[2]), float(s.radii_m[j]), float(s.radius_rates_mps[j]), 0.0, oid,
                MAV_FRAME_LOCAL_NED, action))

    # ------------------------------------------------------------------ message builders
    def _pose_stream_ok(self) -> bool:
        return self.position_valid and not self._fault("pose_stream_stop")

    def _reported_pose(self, pos: FloatArray, vel: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The pose LOCAL_POSITION_NED / ODOMETRY carry: the estimate, or under pose_nan
        non-finite values, under pose_freeze the estimate latched when the window began."""
        t = self.t_boot_s()
        for f in self.faults.active("pose_nan", t):
            bad = np.full(3, float(f.args["value"]))
            return bad, bad
        if self.faults.is_active("pose_freeze", t):
            if self._frozen_pose is None:
                self._frozen_pose = (pos.copy(), vel.copy())
                self.counters["fault_pose_freeze"] += 1
            return self._frozen_pose
        self._frozen_pose = None
        return pos, vel

    def _build(self, msg_id: int, streaming: bool = False) -> Any:
        """The message PX4 would send for ``msg_id`` now, or None (unknown / not valid)."""
        mav = self._mav
        t_boot = self.t_wire_s()
        ms = int(t_boot * 1000) & 0xFFFFFFFF
        us = int(t_boot * 1e6)
        pos = self.estimated_position_ned_m
        vel = self.estimated_velocity_ned_mps
        if msg_id == HEARTBEAT:
            return self._heartbeat()
        if msg_id == MSG_ID_AUTOPILOT_VERSION:
            return self._autopilot_version()
        if msg_id == SYS_STATUS:
            return self._sys_status()
        if msg_id == ATTITUDE:
            roll, pitch, _ = tilt_attitude(self._last_cmd_ned_mps2, self._yaw_rad)
            return mav.attitude_encode(ms, roll, pitch, self._yaw_rad, 0.0, 0.0, 0.0)
        if msg_id == LOCAL_POSITION_NED:
            if not self._pose_stream_ok():
                return None  # streams/LOCAL_POSITION_NED.hpp: only while xy and v_xy valid
            pos, vel = self._reported_pose(pos, vel)
            return mav.local_position_ned_encode(ms, *map(float, pos), *map(float, vel))
        if msg_id == ODOMETRY:
            if not self._pose_stream_ok():
                return None
            pos, vel = self._reported_pose(pos, vel)
            # streams/ODOMETRY.hpp: EKF2's odometry has pose and velocity frame NED; only the
            # diagonal variances are filled, the rest of each covariance is NaN
            _, _, dcm = tilt_attitude(self._last_cmd_ned_mps2, self._yaw_rad)
            q = dcm_to_quaternion(dcm)
            pose_cov = [math.nan] * 21
            vel_cov = [math.nan] * 21
            for i in (0, 6, 11):
                pose_cov[i] = 0.01
                vel_cov[i] = 0.01
            for i in (15, 18, 20):
                pose_cov[i] = 1e-4
            return mav.odometry_encode(
                us, MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_NED, *map(float, pos), q,
                *map(float, vel), 0.0, 0.0, 0.0, pose_cov, vel_cov, self.reset_counter,
                MAV_ESTIMATOR_TYPE_AUTOPILOT, 0)
        if msg_id == GLOBAL_POSITION_INT:
            if not self.position_valid:
                return None
            lat, lon = self._ned_to_latlon(pos)
            return mav.global_position_int_encode(
                ms, lat, lon, int((self.cfg.home_alt_m - pos[2]) * 1000), int(-pos[2] * 1000),
                *(int(max(-32767, min(32767, round(v * 100)))) for v in vel),
                int(math.degrees(self._yaw_rad) % 360.0 * 100))
        if msg_id == GPS_RAW_INT:
            lat, lon = self._ned_to_latlon(self.vehicle.position_m)
            return mav.gps_raw_int_encode(
                us, 3, lat, lon, int((self.cfg.home_alt_m - self.vehicle.position_m[2]) * 1000),
                80, 120, int(math.hypot(vel[0], vel[1]) * 100), 65535, 12)
        if msg_id == ALTITUDE:
            if not self.position_valid:
                return None
            h = float(-pos[2])
            return mav.altitude_encode(us, self.cfg.home_alt_m + h, self.cfg.home_alt_m + h, h,
                                       h, math.nan, math.nan)  # no range sensor
        if msg_id == ESTIMATOR_STATUS:
            flags = EKF_GOOD if self.position_valid else EKF_ATTITUDE
            if self.landed_state == MAV_LANDED_STATE_ON_GROUND:
                flags |= EKF_CONST_POS_MODE  # vehicle_at_rest: SITL sets it while landed
            return mav.estimator_status_encode(us, flags, 0.1, 0.1, 0.1, 0.05, 0.0, 0.0, 0.5, 0.8)
        if msg_id == EXTENDED_SYS_STATE:
            return mav.extended_sys_state_encode(0, self.landed_state)
        if msg_id == HOME_POSITION:
            if not self.position_valid:
                return None
            lat, lon = self._ned_to_latlon(np.zeros(3))
            return mav.home_position_encode(lat, lon, int(self.cfg.home_alt_m * 1000), 0.0, 0.0,
                                            0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, us)
        return self._build_extra(msg_id, ms, us)

    def _build_extra(self, msg_id: int, ms: int, us: int) -> Any:
        """The streams a companion rarely reads but PX4 sends anyway (SITL rates in
        streams.py); content plausible, from the same state as the streams above."""
        mav = self._mav
        pos, vel = self.estimated_position_ned_m, self.estimated_velocity_ned_mps
        if msg_id == TIMESYNC:
            # mavlink_timesync.cpp: PX4 asks (tc1 = 0, ts1 = its time in ns); a companion
            # answers tc1 = its time, ts1 echoed (stt_offboard.link.protocol does)
            self._timesync_sent += 1
            return mav.timesync_encode(0, round(self.t_wire_s() * 1e9))
        if msg_id in (ATTITUDE_QUATERNION, ATTITUDE_TARGET):
            _, _, dcm = tilt_attitude(self._last_cmd_ned_mps2, self._yaw_rad)
            q = list(dcm_to_quaternion(dcm))
            if msg_id == ATTITUDE_QUATERNION:
                return mav.attitude_quaternion_encode(ms, *q, 0.0, 0.0, 0.0, [0.0] * 4)
            thrust = float(np.linalg.norm(self._last_cmd_ned_mps2 - [0.0, 0.0, GRAVITY_MPS2])
                           ) / GRAVITY_MPS2 * self.params.get("MPC_THR_HOVER")
            return mav.attitude_target_encode(ms, 0, q, 0.0, 0.0, 0.0,
                                              min(1.0, thrust) if self.armed else 0.0)
        if msg_id == HIGHRES_IMU:
            # specific force in body axes ≈ thrust / m (level enough for telemetry); SITL's
            # barometer at the home altitude
            a = self.vehicle.acceleration_mps2 - np.array([0.0, 0.0, GRAVITY_MPS2])
            return mav.highres_imu_encode(us, *map(float, a), 0.0, 0.0, 0.0, 0.21, 0.01, 0.42,
                                          955.0, 0.0, float(self.cfg.home_alt_m - pos[2]),
                                          35.0, 0x1FFF, 0)
        if msg_id == VFR_HUD:
            return mav.vfr_hud_encode(0.0, float(math.hypot(vel[0], vel[1])),
                                      int(math.degrees(self._yaw_rad) % 360.0),
                                      50 if self.armed else 0,
                                      float(self.cfg.home_alt_m - pos[2]), float(-vel[2]))
        if msg_id == POSITION_TARGET_LOCAL_NED:
            sp = self.setpoint
            if sp is None:
                return mav.position_target_local_ned_encode(
                    ms, MAV_FRAME_LOCAL_NED, 0, *map(float, self._hold_ned_m), *([0.0] * 6),
                    float(self._yaw_rad), 0.0)
            return mav.position_target_local_ned_encode(
                ms, MAV_FRAME_LOCAL_NED, 0, *map(float, sp.position_ned_m),
                *map(float, sp.velocity_ned_mps), *map(float, sp.accel_ned_mps2),
                float(sp.yaw_rad), float(sp.yaw_rate_radps))
        if msg_id == SERVO_OUTPUT_RAW:
            pwm = 1500 if self.armed else 900
            return mav.servo_output_raw_encode(us & 0xFFFFFFFF, 0, *([pwm] * 4), *([0] * 12))
        if msg_id == DISTANCE_SENSOR:
            h = max(0.0, float(-self.vehicle.position_m[2]))
            return mav.distance_sensor_encode(ms, 1, 4000, min(4000, round(h * 100)), 0, 0,
                                              25, 0, 0.0, 0.0, [0.0] * 4, 0)
        if msg_id == BATTERY_STATUS:
            voltage, remaining = self._battery()
            cells = [round(voltage / 4 * 1000)] * 4 + [65535] * 6
            return mav.battery_status_encode(0, 0, 0, 32767, cells, -1, -1, -1, remaining, 0,
                                             0, [0] * 4, 0, 0)
        if msg_id == SYSTEM_TIME:
            return mav.system_time_encode(0, ms)
        if msg_id == PING:
            self._ping_seq = (self._ping_seq + 1) & 0xFFFFFFFF
            return mav.ping_encode(us, self._ping_seq, 0, 0)
        if msg_id == MISSION_CURRENT:
            return mav.mission_current_encode(0, 0, 0, 0)
        if msg_id == SCALED_PRESSURE:
            return mav.scaled_pressure_encode(ms, 955.0, 0.0, 3500, 0)
        if msg_id == VIBRATION:
            return mav.vibration_encode(us, 0.0, 0.0, 0.0, 0, 0, 0)
        return None

    def _ned_to_latlon(self, pos: FloatArray) -> tuple[int, int]:
        lat0 = math.radians(self.cfg.home_lat_deg)
        lat = self.cfg.home_lat_deg + math.degrees(pos[0] / EARTH_RADIUS_M)
        lon = self.cfg.home_lon_deg + math.degrees(pos[1] / (EARTH_RADIUS_M * math.cos(lat0)))
        return round(lat * 1e7), round(lon * 1e7)

    def _heartbeat(self) -> Any:
        mode = self.nav_mode
        base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED
        if mode.main in (pm.MainMode.AUTO, pm.MainMode.OFFBOARD):
            base |= MAV_MODE_FLAG_AUTO_ENABLED | MAV_MODE_FLAG_GUIDED_ENABLED
        elif mode.main in (pm.MainMode.POSCTL, pm.MainMode.ALTCTL, pm.MainMode.MANUAL,
                           pm.MainMode.STABILIZED):
            base |= MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self.armed:
            base |= MAV_MODE_FLAG_SAFETY_ARMED
        if self.armed and self.nav_mode != self.user_mode:
            state = MAV_STATE_CRITICAL
        else:
            state = MAV_STATE_ACTIVE if self.armed else MAV_STATE_STANDBY
        return self._mav.heartbeat_encode(MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4, base,
                                          mode.custom_mode, state, 3)

    def _sys_status(self) -> Any:
        present = SENSORS_PRESENT | (S_RC if self.rc_present else 0)
        health = present & ~(S_GPS | S_PREARM)
        if self.position_valid:
            health |= S_GPS
        if not self._arming_failure():
            health |= S_PREARM  # SYS_STATUS.hpp: can_arm_mode_flags for the current nav_state
        voltage, remaining = self._battery()
        if self._battery_low():
            health &= ~S_BATTERY
        return self._mav.sys_status_encode(
            present, present, health, 250, int(voltage * 1000), 500, remaining,
            0, 0, 0, 0, 0, 0)

    def _autopilot_version(self) -> Any:
        return self._mav.autopilot_version_encode(
            CAPABILITIES, PX4_VERSION_1_16_0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x26AC,
            0x0011, 0x4E58_5046_414B_4500 & 0xFFFF_FFFF_FFFF_FFFF)


def _trapezoid(t_s: float, dist_m: float, a_max: float,
               v_max: float) -> tuple[float, float, float, bool]:
    """(distance, speed, acceleration, finished) at ``t_s`` of a rest-to-rest trapezoid."""
    if dist_m <= 0.0 or a_max <= 0.0 or v_max <= 0.0:
        return dist_m, 0.0, 0.0, True
    v_peak = min(v_max, math.sqrt(a_max * dist_m))
    t_acc = v_peak / a_max
    d_acc = 0.5 * a_max * t_acc * t_acc
    t_cruise = (dist_m - 2.0 * d_acc) / v_peak
    t_end = 2.0 * t_acc + t_cruise
    if t_s >= t_end:
        return dist_m, 0.0, 0.0, True
    if t_s < t_acc:
        return 0.5 * a_max * t_s * t_s, a_max * t_s, a_max, False
    if t_s < t_acc + t_cruise:
        return d_acc + v_peak * (t_s - t_acc), v_peak, 0.0, False
    r = t_end - t_s
    return dist_m - 0.5 * a_max * r * r, a_max * r, -a_max, False


def _desired_mode(base: int, main: int, sub: int) -> tuple[Px4Mode | None, bool]:
    """Commander.cpp DO_SET_MODE: (mode or None for 'no change', known)."""
    if base & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        if main == pm.MainMode.AUTO:
            if sub == 0:
                return pm.AUTO_MISSION, True
            if sub not in _AUTO_SUBS:
                return None, False  # follow-target, precland, external modes: not in the fake
            return Px4Mode(main, sub), True
        if main in (pm.MainMode.MANUAL, pm.MainMode.ALTCTL, pm.MainMode.POSCTL,
                    pm.MainMode.ACRO, pm.MainMode.STABILIZED, pm.MainMode.OFFBOARD):
            return Px4Mode(main), True
        return None, True
    if base & MAV_MODE_FLAG_AUTO_ENABLED:
        return pm.AUTO_MISSION, True
    if base & MAV_MODE_FLAG_MANUAL_INPUT_ENABLED:
        if base & MAV_MODE_FLAG_GUIDED_ENABLED:
            return pm.POSCTL, True
        if base & MAV_MODE_FLAG_STABILIZE_ENABLED:
            return pm.STABILIZED, True
        return pm.MANUAL, True
    return None, True


def _param_name(raw: object) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]
