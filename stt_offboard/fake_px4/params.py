"""The fake's parameter table: a PX4-like subset with PX4's names, types and defaults.

PX4 serves parameters over the MAVLink parameter protocol with *bytewise* encoding (it announces
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE in AUTOPILOT_VERSION): an INT32 parameter travels
as the four bytes of the integer reinterpreted as a float, not as a float of the same value
(src/modules/mavlink/mavlink_parameters.cpp). A client that reads COM_OBL_RC_ACT = 4 as
``param_value`` gets 5.6e-45 unless it decodes bytewise; the fake does exactly what PX4 does so
that such a client bug shows up here, not in the air.

Indices follow PX4: the parameters sorted by name, 0-based.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9


@dataclass(frozen=True, slots=True)
class ParamDef:
    name: str
    default: float
    is_int: bool
    minimum: float = -math.inf
    maximum: float = math.inf


def _i(name: str, default: int, lo: float = -math.inf, hi: float = math.inf) -> ParamDef:
    return ParamDef(name, float(default), True, lo, hi)


def _f(name: str, default: float, lo: float = -math.inf, hi: float = math.inf) -> ParamDef:
    return ParamDef(name, float(default), False, lo, hi)


# Defaults of PX4 v1.16 (src/modules/commander/commander_params.c, mc_pos_control/*.c,
# navigator/*.c, land_detector); COM_RC_IN_MODE/COM_RCL_EXCEPT as in a stock SITL airframe.
PX4_PARAMS: tuple[ParamDef, ...] = (
    _f("COM_DISARM_LAND", 2.0, -1.0, 20.0),
    _f("COM_DISARM_PRFLT", 10.0, -1.0, 20.0),
    _f("COM_FAIL_ACT_T", 5.0, 0.0, 25.0),
    _i("COM_LOW_BAT_ACT", 0, 0, 3),
    _i("COM_OBL_RC_ACT", 0, 0, 7),
    _f("COM_OF_LOSS_T", 1.0, 0.0, 60.0),
    _i("COM_RCL_EXCEPT", 0, 0, 31),
    _i("COM_RC_IN_MODE", 3, 0, 4),
    _i("EKF2_HGT_REF", 1, 0, 3),
    _f("MIS_TAKEOFF_ALT", 2.5, 0.0, 100.0),
    _f("MPC_ACC_DOWN_MAX", 3.0, 2.0, 15.0),
    _f("MPC_ACC_HOR", 3.0, 2.0, 15.0),
    _f("MPC_ACC_UP_MAX", 4.0, 1.0, 15.0),
    _f("MPC_LAND_ALT1", 10.0, 0.0, 122.0),
    _f("MPC_LAND_ALT2", 5.0, 0.0, 122.0),
    _f("MPC_LAND_ALT3", 1.0, 0.0, 122.0),
    _f("MPC_LAND_CRWL", 0.3, 0.1, 10.0),
    _f("MPC_LAND_SPEED", 0.7, 0.6, 10.0),
    _f("MPC_THR_HOVER", 0.5, 0.1, 0.8),
    _f("MPC_TILTMAX_AIR", 45.0, 20.0, 89.0),
    _f("MPC_TKO_RAMP_T", 3.0, 0.0, 5.0),
    _f("MPC_TKO_SPEED", 1.5, 1.0, 5.0),
    _f("MPC_XY_CRUISE", 5.0, 3.0, 20.0),
    _f("MPC_XY_P", 0.95, 0.0, 2.0),
    _f("MPC_XY_VEL_I_ACC", 0.4, 0.0, 60.0),
    _f("MPC_XY_VEL_MAX", 12.0, 0.0, 20.0),
    _f("MPC_XY_VEL_P_ACC", 1.8, 1.2, 5.0),
    _f("MPC_Z_P", 1.0, 0.0, 1.5),
    _f("MPC_Z_VEL_I_ACC", 2.0, 0.2, 3.0),
    _f("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0),
    _f("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0),
    _f("MPC_Z_VEL_P_ACC", 4.0, 2.0, 15.0),
    _i("MAV_COMP_ID", 1, 1, 250),
    _i("MAV_SYS_ID", 1, 1, 250),
    _i("NAV_DLL_ACT", 0, 0, 6),
    _i("NAV_RCL_ACT", 2, 1, 6),
    _f("RTL_DESCEND_ALT", 10.0, 0.0, 500.0),
    _f("RTL_RETURN_ALT", 30.0, 0.0, 500.0),
)


class ParamError(ValueError):
    """An unknown parameter name or a value PX4 would not accept (names both)."""


def int_to_wire(value: int) -> float:
    """INT32 → the float whose four bytes are the integer's (MAVLink bytewise encoding)."""
    return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])


def wire_to_int(value: float) -> int:
    """Inverse of :func:`int_to_wire`."""
    return int(struct.unpack("<i", struct.pack("<f", float(value)))[0])


class ParamStore:
    """Name → value, with PX4's types, bounds and alphabetical indices."""

    def __init__(self, overrides: dict[str, float] | None = None) -> None:
        self._defs = {d.name: d for d in PX4_PARAMS}
        self.names: tuple[str, ...] = tuple(sorted(self._defs))
        self._values = {d.name: d.default for d in PX4_PARAMS}
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def __contains__(self, name: str) -> bool:
        return name in self._defs

    def __len__(self) -> int:
        return len(self.names)

    def get(self, name: str) -> float:
        try:
            return self._values[name]
        except KeyError:
            raise ParamError(f"unknown PX4 parameter {name!r}") from None

    def get_int(self, name: str) -> int:
        return round(self.get(name))

    def is_int(self, name: str) -> bool:
        return self._defs[name].is_int

    def index_of(self, name: str) -> int:
        return self.names.index(name)

    def set(self, name: str, value: float) -> float:
        """Set and return the stored value; raises :class:`ParamError` when PX4 would refuse."""
        if name not in self._defs:
            raise ParamError(f"unknown PX4 parameter {name!r}")
        d = self._defs[name]
        v = float(value)
        if not math.isfinite(v):
            raise ParamError(f"parameter {name}: value must be finite, got {value!r}")
        if d.is_int:
            if v != round(v):
                raise ParamError(f"parameter {name} is INT32, got {value!r}")
            v = float(round(v))
        if not (d.minimum <= v <= d.maximum):
            raise ParamError(f"parameter {name}: {v} outside [{d.minimum}, {d.maximum}]")
        self._values[name] = v
        return v

    def wire(self, name: str) -> tuple[float, int]:
        """(param_value, param_type) as PX4 puts them in PARAM_VALUE."""
        if self._defs[name].is_int:
            return int_to_wire(self.get_int(name)), MAV_PARAM_TYPE_INT32
        return self.get(name), MAV_PARAM_TYPE_REAL32

    def from_wire(self, name: str, value: float, param_type: int) -> float:
        """Decode a PARAM_SET value for ``name`` (bytewise for INT32, as PX4 expects)."""
        if name not in self._defs:
            raise ParamError(f"unknown PX4 parameter {name!r}")
        if self._defs[name].is_int:
            if param_type in (1, 2, 3, 4, 5, 6):  # (U)INT8..INT32: bytewise
                return float(wire_to_int(value))
            raise ParamError(f"parameter {name} is INT32, PARAM_SET carried type {param_type}")
        return float(value)
