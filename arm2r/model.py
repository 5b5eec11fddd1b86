"""Model parameters of the planar 2R arm.

Conventions (used by every module of arm2r):

* The arm moves in the x-y plane of frame ``base_link``; both joints turn about +z.
* Joint angles are RELATIVE (as in URDF and ``sensor_msgs/JointState``): ``q1`` is the angle of
  link 1 from +x, ``q2`` is the angle of link 2 relative to link 1. Radians, counter-clockwise
  positive. The handwritten notes use ABSOLUTE angles (theta2 of link 2 from +x); see
  :func:`arm2r.kinematics.absolute_from_relative` for the conversion.
* Link i has length ``l_i`` (m), mass ``m_i`` (kg), centre of mass at distance ``r_i`` (m) from
  its proximal joint along the link, and inertia ``I_i`` (kg m^2) about its centre of mass
  (axis +z). Defaults are uniform rods: ``r = l/2``, ``I = m l^2 / 12``.
* ``gravity`` is the gravity acceleration vector (gx, gy) in ``base_link`` (m/s^2); the default
  (0, -9.81) points along -y.
* Joint friction: viscous ``b_i`` (N m s/rad) and Coulomb ``fc_i`` (N m).
* Limits: joint positions ``q_i_min <= q_i <= q_i_max`` (rad, hard stops in simulation) and
  efforts ``|tau_i| <= tau_i_max`` (N m). All SI.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from typing import TypeVar

from arm2r.inputs import as_number

#: Smallest accepted min_q det M(q) / ((I1 + m1 r1^2 + m2 l1^2)(I2 + m2 r2^2)): below it M is
#: singular somewhere or too ill-conditioned to invert in floating point.
MASS_MATRIX_RATIO_MIN = 1e-12

_NAN = float('nan')
DerivedT = TypeVar('DerivedT')


@dataclass(frozen=True)
class ArmParams:
    """Physical parameters of the 2R arm, validated on construction.

    ``r1, r2, I1, I2`` left as NaN mean "uniform rod" and are filled in as ``l/2`` and
    ``m l^2/12``. Invalid values raise ``ValueError`` naming the field and the value.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.5, m1=2.0, m2=1.0)
        >>> p.r2, p.I1
        (0.25, 0.16666666666666666)
        >>> ArmParams(l1=-1.0)
        Traceback (most recent call last):
        ...
        ValueError: ArmParams.l1 must be > 0 (got -1.0)

    """

    l1: float = 1.0
    l2: float = 0.8
    m1: float = 1.0
    m2: float = 0.8
    r1: float = _NAN
    r2: float = _NAN
    I1: float = _NAN  # noqa: E741 - the physics name
    I2: float = _NAN
    gravity: tuple[float, float] = (0.0, -9.81)
    b1: float = 0.0
    b2: float = 0.0
    fc1: float = 0.0
    fc2: float = 0.0
    q1_min: float = -2.0 * math.pi
    q1_max: float = 2.0 * math.pi
    q2_min: float = -math.pi
    q2_max: float = math.pi
    tau1_max: float = 50.0
    tau2_max: float = 25.0
    # Velocity scale (rad/s) of the smooth Coulomb friction model fc * tanh(qd / coulomb_eps):
    # a true sign() makes the ODE stiff at qd = 0, which fixed-step integrators handle badly.
    coulomb_eps: float = field(default=1e-3)

    def __post_init__(self) -> None:
        # Fill the uniform-rod defaults first, so validation sees the values actually used.
        if _is_nan(self.r1):
            object.__setattr__(self, 'r1', _num('l1', self.l1) / 2.0)
        if _is_nan(self.r2):
            object.__setattr__(self, 'r2', _num('l2', self.l2) / 2.0)
        if _is_nan(self.I1):
            object.__setattr__(self, 'I1', _rod_inertia('1', self.m1, self.l1))
        if _is_nan(self.I2):
            object.__setattr__(self, 'I2', _rod_inertia('2', self.m2, self.l2))
        self._validate()
        # what derived() made from these values (not a field: no part of ==, hash or repr)
        object.__setattr__(self, '_derived', {})

    def _validate(self) -> None:
        for f in fields(self):
            if f.name != 'gravity':
                limit_field = f.name.startswith(('q1_', 'q2_'))
                object.__setattr__(self, f.name, _num(f.name, getattr(self, f.name),
                                                      finite=not limit_field))
        g = self.gravity
        if isinstance(g, str | bytes) or not hasattr(g, '__len__') or len(g) != 2:
            raise ValueError(f'ArmParams.gravity must be a pair (gx, gy) (got {g!r})')
        object.__setattr__(self, 'gravity', (_num('gravity[0]', g[0]), _num('gravity[1]', g[1])))
        for name in ('l1', 'l2', 'm1', 'm2', 'tau1_max', 'tau2_max', 'coulomb_eps'):
            _require(name, getattr(self, name), getattr(self, name) > 0, '> 0')
        for name in ('I1', 'I2', 'b1', 'b2', 'fc1', 'fc2'):
            _require(name, getattr(self, name), getattr(self, name) >= 0, '>= 0')
        _require('r1', self.r1, 0 <= self.r1 <= self.l1, f'in [0, l1={self.l1}]')
        _require('r2', self.r2, 0 <= self.r2 <= self.l2, f'in [0, l2={self.l2}]')
        _require('q1_min', self.q1_min, self.q1_min < self.q1_max, f'< q1_max={self.q1_max}')
        _require('q2_min', self.q2_min, self.q2_min < self.q2_max, f'< q2_max={self.q2_max}')
        self._check_mass_matrix()

    def _check_mass_matrix(self) -> None:
        # det M(q) = (I1 + m1 r1^2 + m2 l1^2)(I2 + m2 r2^2) - (m2 l1 r2 cos q2)^2 is smallest at
        # cos q2 = +-1, where it equals (I1 + m1 r1^2)(I2 + m2 r2^2) + m2 l1^2 I2 (no
        # cancellation). Relative to the product of the diagonal terms this is the scale-free
        # ratio below (each fraction in [0, 1], no product that could under- or overflow):
        # 0 for a singular M (e.g. point masses at the joints), small for an ill-conditioned one.
        own1 = self.I1 + self.m1 * self.r1 * self.r1
        elbow = self.m2 * self.l1 * self.l1
        j1 = own1 + elbow
        a3 = self.I2 + self.m2 * self.r2 * self.r2
        ratio = own1 / j1 + elbow / j1 * (self.I2 / a3) if a3 > 0.0 else 0.0
        if not ratio > MASS_MATRIX_RATIO_MIN:
            raise ValueError(
                'ArmParams.I1 must give a non-singular mass matrix: min over q of det M / '
                f'((I1 + m1 r1^2 + m2 l1^2)(I2 + m2 r2^2)) = {ratio!r} (with I1={self.I1!r}, '
                f'r1={self.r1!r}, I2={self.I2!r}, r2={self.r2!r})')
        a2 = self.m2 * self.l1 * self.r2
        if not math.isfinite(own1 * a3 + elbow * self.I2 + a2 * a2 + j1 + a3):
            raise ValueError(
                f'ArmParams.l1, l2, m1, m2 are too large for a float: det M overflows (l1='
                f'{self.l1!r}, l2={self.l2!r}, m1={self.m1!r}, m2={self.m2!r})')

    @property
    def reach_max(self) -> float:
        """Outer workspace radius l1 + l2 (m)."""
        return self.l1 + self.l2

    @property
    def reach_min(self) -> float:
        """Inner workspace radius |l1 - l2| (m)."""
        return abs(self.l1 - self.l2)

    def derived(self, build: Callable[[ArmParams], DerivedT]) -> DerivedT:
        """The data ``build(self)`` derives from these parameters, made once and kept with them.

        Pinocchio's Model / Data split: each core module derives what its formulas need (e.g.
        the mass-matrix coefficients) with its own ``build``, on first use; the result lives in
        this (immutable) object, so it is never stale and never outlives it.
        """
        made = self._derived
        try:
            return made[build]
        except KeyError:
            value = made[build] = build(self)
            return value

    def with_changes(self, **changes: float) -> ArmParams:
        """Return a validated copy with some fields changed (``dataclasses.replace``).

        Fields that were defaulted from the rod formulas (r, I) are recomputed when the length
        or mass they derive from changes and they are not given explicitly.
        """
        rod = {
            'r1': ('l1',), 'r2': ('l2',), 'I1': ('m1', 'l1'), 'I2': ('m2', 'l2'),
        }
        for derived, sources in rod.items():
            if derived not in changes and any(s in changes for s in sources):
                if getattr(self, derived) == ArmParams._rod_value(self, derived):
                    changes[derived] = _NAN
        return replace(self, **changes)

    def _rod_value(self, name: str) -> float:
        return {
            'r1': self.l1 / 2.0, 'r2': self.l2 / 2.0,
            'I1': self.m1 * self.l1 * self.l1 / 12.0, 'I2': self.m2 * self.l2 * self.l2 / 12.0,
        }[name]


def _is_nan(value: object) -> bool:
    return isinstance(value, float) and math.isnan(value)


def _num(name: str, value: object, finite: bool = True) -> float:
    return as_number(f'ArmParams.{name}', value, finite=finite)


def _rod_inertia(index: str, mass: object, length: object) -> float:
    """``m l^2 / 12`` (kg m^2) of a uniform rod; ValueError naming ``l`` if it overflows."""
    m, l = _num(f'm{index}', mass), _num(f'l{index}', length)  # noqa: E741
    inertia = m * l * l / 12.0
    if inertia - inertia != 0.0:
        raise ValueError(f'ArmParams.l{index} = {l!r} is too large: the uniform-rod inertia '
                         f'm{index} l{index}^2 / 12 overflows a float')
    return inertia


def _require(name: str, value: float, ok: bool, what: str) -> None:
    if not ok:
        raise ValueError(f'ArmParams.{name} must be {what} (got {value!r})')
