"""Shared test helpers (import: ``from helpers import assert_close, arms, fk_by_hand``).

Reference formulas here are written out by hand from the notes, sharing no code with arm2r, so
a test that compares against them checks the package rather than itself.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import strategies as st

from arm2r.model import ArmParams

angles = st.floats(-math.pi, math.pi)
pairs = st.tuples(angles, angles)


def assert_close(actual, desired, rtol=0.0, atol=0.0):
    """np.testing.assert_allclose without its silent default rtol=1e-7: tolerances explicit."""
    np.testing.assert_allclose(actual, desired, rtol=rtol, atol=atol)


def fk_by_hand(l1: float, l2: float, q) -> tuple[float, float]:
    """End-effector (x, y) in m: the notes' eq. (1) in absolute angles theta1 = q1,
    theta2 = q1 + q2 (q relative, rad)."""
    th1, th2 = q[0], q[0] + q[1]
    return (l1 * math.cos(th1) + l2 * math.cos(th2),
            l1 * math.sin(th1) + l2 * math.sin(th2))


@st.composite
def arms(draw, friction: bool = False, uniform: bool = False) -> ArmParams:
    """Valid parameters: non-uniform centres of mass and inertias and a tilted gravity (or
    uniform rods with only the lengths drawn, ``uniform=True``); ``friction`` adds viscous and
    Coulomb friction."""
    l1 = draw(st.floats(0.1, 2.0))
    l2 = draw(st.floats(0.1, 2.0))
    if uniform:
        return ArmParams(l1=l1, l2=l2)
    m1 = draw(st.floats(0.1, 5.0))
    m2 = draw(st.floats(0.1, 5.0))
    extra = {}
    if friction:
        extra = {'b1': draw(st.floats(0.0, 2.0)), 'b2': draw(st.floats(0.0, 2.0)),
                 'fc1': draw(st.floats(0.0, 1.0)), 'fc2': draw(st.floats(0.0, 1.0)),
                 'coulomb_eps': draw(st.floats(1e-3, 1e-1))}
    return ArmParams(l1=l1, l2=l2, m1=m1, m2=m2,
                     r1=draw(st.floats(0.0, 1.0)) * l1, r2=draw(st.floats(0.0, 1.0)) * l2,
                     I1=draw(st.floats(1e-3, 1.0)) * m1 * l1 ** 2,
                     I2=draw(st.floats(1e-3, 1.0)) * m2 * l2 ** 2,
                     gravity=(draw(st.floats(-15.0, 15.0)), draw(st.floats(-15.0, 15.0))),
                     **extra)


def big_endian_joint_state(sec: int, nanosec: int, names, position, velocity) -> bytes:
    """A sensor_msgs/JointState in big-endian CDR (encapsulation 00 00), as a DDS peer on a
    big-endian machine sends it; frame_id '' and no efforts. Written out by hand (XCDR1:
    alignment to a field's size from the end of the 4-byte header), not with arm2r.wire."""
    import struct

    out = bytearray()

    def align(n: int) -> None:
        out.extend(bytes(-len(out) % n))

    def string(text: str) -> None:
        align(4)
        raw = text.encode()
        out.extend(struct.pack('>I', len(raw) + 1) + raw + b'\0')

    def doubles(values) -> None:
        align(4)
        out.extend(struct.pack('>I', len(values)))
        if values:
            align(8)
            out.extend(struct.pack(f'>{len(values)}d', *values))

    out.extend(struct.pack('>iI', sec, nanosec))
    string('')
    align(4)
    out.extend(struct.pack('>I', len(names)))
    for name in names:
        string(name)
    for values in (position, velocity, ()):
        doubles(values)
    return b'\x00\x00\x00\x00' + bytes(out)
