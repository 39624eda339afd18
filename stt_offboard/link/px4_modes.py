"""PX4 custom flight modes as carried in HEARTBEAT.custom_mode (pure, no I/O).

PX4 packs ``union px4_custom_mode { uint16_t reserved; uint8_t main_mode; uint8_t sub_mode; }``
little-endian into the uint32 ``custom_mode``: main mode << 16, sub mode << 24
(PX4-Autopilot ``src/modules/commander/px4_custom_mode.h``). MAV_CMD_DO_SET_MODE takes the two
bytes separately: param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED (1), param2 = main, param3 = sub;
Commander casts each to uint8, so never send the packed word.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128


class MainMode(enum.IntEnum):
    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8
    TERMINATION = 10


class AutoSubMode(enum.IntEnum):
    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    PRECLAND = 9


@dataclass(frozen=True, slots=True)
class Px4Mode:
    """A PX4 mode: main mode plus sub mode (0 unless main is AUTO)."""

    main: int
    sub: int = 0

    @property
    def custom_mode(self) -> int:
        """The packed uint32 as it appears in HEARTBEAT.custom_mode."""
        return ((self.main & 0xFF) << 16) | ((self.sub & 0xFF) << 24)

    @staticmethod
    def from_custom_mode(custom_mode: int) -> Px4Mode:
        return Px4Mode(main=(custom_mode >> 16) & 0xFF, sub=(custom_mode >> 24) & 0xFF)

    def set_mode_params(self) -> tuple[float, float, float]:
        """param1..param3 of MAV_CMD_DO_SET_MODE for this mode."""
        return (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(self.main), float(self.sub))

    @property
    def name(self) -> str:
        try:
            main = MainMode(self.main).name
        except ValueError:
            return f"UNKNOWN({self.main}.{self.sub})"
        if self.main == MainMode.AUTO:
            try:
                return f"AUTO.{AutoSubMode(self.sub).name}"
            except ValueError:
                return f"AUTO.UNKNOWN({self.sub})"
        return main

    def __str__(self) -> str:
        return self.name


OFFBOARD = Px4Mode(MainMode.OFFBOARD)
POSCTL = Px4Mode(MainMode.POSCTL)
ALTCTL = Px4Mode(MainMode.ALTCTL)
MANUAL = Px4Mode(MainMode.MANUAL)
STABILIZED = Px4Mode(MainMode.STABILIZED)
AUTO_TAKEOFF = Px4Mode(MainMode.AUTO, AutoSubMode.TAKEOFF)
AUTO_LOITER = Px4Mode(MainMode.AUTO, AutoSubMode.LOITER)
AUTO_MISSION = Px4Mode(MainMode.AUTO, AutoSubMode.MISSION)
AUTO_RTL = Px4Mode(MainMode.AUTO, AutoSubMode.RTL)
AUTO_LAND = Px4Mode(MainMode.AUTO, AutoSubMode.LAND)
