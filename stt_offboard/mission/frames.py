"""THE one place ENU ↔ NED is converted (mission files may be written in either).

ENU: x east, y north, z up; NED (PX4 local): n north, e east, d down, both about PX4's local
origin. The map is (n, e, d) = (y_enu, x_enu, −z_enu) for positions and velocities alike, and
in 2D (n, e) = (y, x). It is a linear map M with M² = I, so the same function converts back.
Boxes are mapped corner by corner and re-sorted per axis (the z axis flips, so ENU's lower
corner holds NED's upper d). Obstacle motion laws are mapped exactly, except a random walk's
seeded realisation, which is drawn in the frame it is evaluated in (NED).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Literal

from stt_offboard.sim.obstacles import (
    Bouncing,
    Circular,
    ConstantVelocity,
    Motion,
    ObstacleSpec,
)

Frame = Literal["enu", "ned"]

__all__ = ["Frame", "box_to_ned", "enu_to_ned", "ned_to_enu", "spec_to_ned", "to_ned"]


def enu_to_ned(v: Sequence[float]) -> tuple[float, ...]:
    """(x, y, z) ENU → (n, e, d) = (y, x, −z); (x, y) → (n, e) = (y, x). Positions and
    velocities alike (the map is linear, no offset)."""
    if len(v) == 3:
        return (float(v[1]), float(v[0]), 0.0 - float(v[2]))  # 0.0 - : no -0.0
    if len(v) == 2:
        return (float(v[1]), float(v[0]))
    raise ValueError(f"a position or velocity has 2 or 3 components, got {tuple(v)!r}")


def ned_to_enu(v: Sequence[float]) -> tuple[float, ...]:
    """(n, e, d) → (x, y, z) = (e, n, −d): the same map (M² = I)."""
    return enu_to_ned(v)


def to_ned(v: Sequence[float], frame: Frame) -> tuple[float, ...]:
    """A position or velocity given in ``frame`` → NED (a copy as floats if already NED)."""
    if frame == "ned":
        return tuple(float(x) for x in v)
    return enu_to_ned(v)


def box_to_ned(lo: Sequence[float], hi: Sequence[float], frame: Frame
               ) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """An axis-aligned box [lo, hi] in ``frame`` → (lo, hi) in NED, re-sorted per axis."""
    a, b = to_ned(lo, frame), to_ned(hi, frame)
    return (tuple(min(x, y) for x, y in zip(a, b, strict=True)),
            tuple(max(x, y) for x, y in zip(a, b, strict=True)))


def _motion_to_ned(m: Motion, frame: Frame, dim: int) -> Motion:
    if isinstance(m, ConstantVelocity):
        return ConstantVelocity(to_ned(m.start_m, frame), to_ned(m.velocity_mps, frame))
    if isinstance(m, Bouncing):
        # reflection at a box wall commutes with flipping that axis: exact
        lo, hi = box_to_ned(m.box_lo_m, m.box_hi_m, frame)
        return Bouncing(to_ned(m.start_m, frame), to_ned(m.velocity_mps, frame), lo, hi)
    if isinstance(m, Circular):
        # o(t) = c + R (cos e₁ + sin e₂) is linear in (c, e₁, e₂): map all three, with the
        # default plane made explicit (its axes are the file frame's first two)
        a1 = m.axis1 if m.axis1 is not None else (1.0,) + (0.0,) * (dim - 1)
        a2 = m.axis2 if m.axis2 is not None else (0.0, 1.0) + (0.0,) * (dim - 2)
        return replace(m, centre_m=to_ned(m.centre_m, frame), axis1=to_ned(a1, frame),
                       axis2=to_ned(a2, frame))
    lo, hi = box_to_ned(m.box_lo_m, m.box_hi_m, frame)
    return replace(m, start_m=to_ned(m.start_m, frame), box_lo_m=lo, box_hi_m=hi)


def spec_to_ned(spec: ObstacleSpec, frame: Frame, dim: int) -> ObstacleSpec:
    """An obstacle script written in ``frame`` → the same script in NED (radius law as is)."""
    if frame == "ned":
        return spec
    return replace(spec, motion=_motion_to_ned(spec.motion, frame, dim))
