"""Parameter specifications: names, defaults, ranges and units, ROS-free.

Every node declares its ROS parameters from a tuple of :class:`ParamSpec` (in
:mod:`arm2r.ros.common`) and validates them in one place: the node's config dataclass, built by
:func:`check_values` and the dataclass's own cross-field checks. The same specs give the
``--help`` text and the parameter table of the README.

The arm model parameters (:data:`ARM_PARAMETERS`) are shared by all three nodes; the shipped
``config/arm2r.yaml`` sets them once for every node with the ``/**`` wildcard.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from arm2r.model import ArmParams

ParamValue = bool | int | float | str | list
_FLOAT_MAX = sys.float_info.max


@dataclass(frozen=True)
class ParamSpec:
    """One ROS parameter: its name, default (which fixes its type), meaning, unit and range.

    ``minimum``/``maximum`` bound numbers (inclusive) and every element of a number array;
    ``choices`` lists the allowed strings; ``length`` fixes an array's length;
    ``read_only`` parameters can only be set at start-up (e.g. joint names, topic layout).
    """

    name: str
    default: ParamValue
    description: str
    unit: str = ''
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] = ()
    length: int | None = None
    read_only: bool = False

    def help_line(self) -> str:
        """One line for ``--help`` and docs: name, default, unit, range, meaning."""
        parts = [f'{self.name} (default {self.default!r}']
        if self.unit:
            parts.append(f', {self.unit}')
        if self.minimum is not None or self.maximum is not None:
            parts.append(f', range [{self.minimum}, {self.maximum}]')
        if self.choices:
            parts.append(', one of ' + '|'.join(self.choices))
        parts.append(f'): {self.description}')
        return ''.join(parts)


def check_value(spec: ParamSpec, value: Any) -> ParamValue:
    """Validate one value against its spec; return it normalised (ints to floats for doubles).

    Raises ``ValueError`` naming the parameter, the value and the rule it breaks.

    Example:
        >>> check_value(ParamSpec('dt', 0.001, 'step', 's', 1e-6, 0.1), 0.5)
        Traceback (most recent call last):
        ...
        ValueError: parameter 'dt' = 0.5 is above its maximum 0.1 s

    """
    name = spec.name
    default = spec.default
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f'parameter {name!r} must be a bool (got {value!r})')
        return value
    if isinstance(default, (int, float)):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f'parameter {name!r} must be a number (got {value!r})')
        if isinstance(default, int) and not isinstance(value, int):
            raise ValueError(f'parameter {name!r} must be an integer (got {value!r})')
        _check_number(spec, value)
        return value if isinstance(default, int) else float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ValueError(f'parameter {name!r} must be a string (got {value!r})')
        if spec.choices and value not in spec.choices:
            raise ValueError(
                f'parameter {name!r} = {value!r} is not one of {", ".join(spec.choices)}')
        return value
    # arrays
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
        try:
            value = list(value)
        except TypeError:
            raise ValueError(f'parameter {name!r} must be an array (got {value!r})') from None
    items = list(value)
    if spec.length is not None and len(items) != spec.length:
        raise ValueError(
            f'parameter {name!r} must have {spec.length} elements (got {len(items)}: {items!r})')
    if default and isinstance(default[0], str):
        if not all(isinstance(v, str) and v for v in items):
            raise ValueError(f'parameter {name!r} must be non-empty strings (got {items!r})')
        if len(set(items)) != len(items):
            raise ValueError(f'parameter {name!r} has duplicate entries ({items!r})')
        return items
    out = []
    for v in items:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f'parameter {name!r} must hold numbers (got {items!r})')
        _check_number(spec, v)
        out.append(float(v))
    return out


def _check_number(spec: ParamSpec, value: float) -> None:
    unit = f' {spec.unit}' if spec.unit else ''
    if isinstance(value, int) and not -_FLOAT_MAX <= value <= _FLOAT_MAX:
        raise ValueError(f'parameter {spec.name!r} is out of the float range (an integer of '
                         f'{len(str(abs(value)))} digits)')
    if not math.isfinite(value):
        raise ValueError(f'parameter {spec.name!r} must be finite (got {value!r})')
    if spec.minimum is not None and value < spec.minimum:
        raise ValueError(
            f'parameter {spec.name!r} = {value!r} is below its minimum {spec.minimum}{unit}')
    if spec.maximum is not None and value > spec.maximum:
        raise ValueError(
            f'parameter {spec.name!r} = {value!r} is above its maximum {spec.maximum}{unit}')


def check_values(specs: Sequence[ParamSpec], values: Mapping[str, Any]) -> dict[str, ParamValue]:
    """Validate every spec'd value (missing ones take their default); return a normalised dict."""
    return {s.name: check_value(s, values.get(s.name, s.default)) for s in specs}


_ROD = 'negative = uniform rod'

#: The arm model, shared by every node (see :class:`arm2r.model.ArmParams` for the meaning).
ARM_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('l1', 1.0, 'length of link 1', 'm', 1e-3, 100.0),
    ParamSpec('l2', 0.8, 'length of link 2', 'm', 1e-3, 100.0),
    ParamSpec('m1', 1.0, 'mass of link 1', 'kg', 1e-3, 1e4),
    ParamSpec('m2', 0.8, 'mass of link 2', 'kg', 1e-3, 1e4),
    ParamSpec('r1', -1.0, f'joint 1 to centre of mass of link 1 ({_ROD}: l1/2)', 'm', -1.0, 100.0),
    ParamSpec('r2', -1.0, f'joint 2 to centre of mass of link 2 ({_ROD}: l2/2)', 'm', -1.0, 100.0),
    ParamSpec('I1', -1.0, f'inertia of link 1 about its COM ({_ROD}: m1 l1^2/12)', 'kg m^2',
              -1.0, 1e6),
    ParamSpec('I2', -1.0, f'inertia of link 2 about its COM ({_ROD}: m2 l2^2/12)', 'kg m^2',
              -1.0, 1e6),
    ParamSpec('gravity', [0.0, -9.81], 'gravity vector (gx, gy) in base_link', 'm/s^2',
              -100.0, 100.0, length=2),
    ParamSpec('b1', 0.0, 'viscous friction of joint 1', 'N m s/rad', 0.0, 1e3),
    ParamSpec('b2', 0.0, 'viscous friction of joint 2', 'N m s/rad', 0.0, 1e3),
    ParamSpec('fc1', 0.0, 'Coulomb friction of joint 1', 'N m', 0.0, 1e3),
    ParamSpec('fc2', 0.0, 'Coulomb friction of joint 2', 'N m', 0.0, 1e3),
    ParamSpec('q1_min', -2.0 * math.pi, 'lower position limit of joint 1', 'rad', -100.0, 100.0),
    ParamSpec('q1_max', 2.0 * math.pi, 'upper position limit of joint 1', 'rad', -100.0, 100.0),
    ParamSpec('q2_min', -math.pi, 'lower position limit of joint 2', 'rad', -100.0, 100.0),
    ParamSpec('q2_max', math.pi, 'upper position limit of joint 2', 'rad', -100.0, 100.0),
    ParamSpec('tau1_max', 50.0, 'effort limit of joint 1', 'N m', 1e-3, 1e6),
    ParamSpec('tau2_max', 25.0, 'effort limit of joint 2', 'N m', 1e-3, 1e6),
)


def arm_params_from_values(values: Mapping[str, Any]) -> ArmParams:
    """Build :class:`ArmParams` from ROS parameter values (checked against ARM_PARAMETERS).

    Negative r/I select the uniform-rod value. Raises ``ValueError`` naming the parameter.

    Example:
        >>> arm_params_from_values({'l1': 2.0}).r1
        1.0

    """
    v = check_values(ARM_PARAMETERS, values)
    kwargs: dict[str, Any] = {k: v[k] for k in v if k != 'gravity'}
    for rod_field in ('r1', 'r2', 'I1', 'I2'):
        if kwargs[rod_field] < 0.0:
            kwargs[rod_field] = float('nan')
    kwargs['gravity'] = tuple(v['gravity'])
    try:
        return ArmParams(**kwargs)
    except ValueError as err:
        # "ArmParams.r1 must be ..." -> "parameter 'r1' must be ..."
        text = str(err)
        if text.startswith('ArmParams.'):
            field_name, _, rest = text[len('ArmParams.'):].partition(' ')
            text = f'parameter {field_name!r} {rest}'
        raise ValueError(text) from None
