"""Where a node's arm model comes from: the graph's ``robot_description`` or its parameters.

The simulator publishes its model as URDF (:func:`arm2r.urdf.robot_description`) on
``robot_description``; kinematics and the controller take the model from it by default
(``model_source: robot_description``), so ``ros2 param set /dynamics l1 1.2`` moves every
node's model at once. ``model_source: parameters`` keeps the node's own arm parameters (an
override, documented in docs/NODES.md); a received description that differs from them is then
a mismatch (an ERROR in /diagnostics naming the fields, :func:`arm2r.urdf.model_mismatch`).

:class:`ModelSource` is ROS-free: the node hands it the description's text and its parameter
values and gets back its validated config, built by the node's own config builder from the
parameter values with the description's URDF fields (:data:`arm2r.urdf.URDF_FIELDS`) put in
their place. Gravity and the Coulomb smoothing scale are not URDF: they stay the parameters'.
The builder's cross-field checks therefore cover the combination (the controller's
``max_effort`` above a described ``tau_max`` refuses the description, and the model in force
is kept). ``frame_prefix`` (:data:`PARAMETERS`) names every frame a node publishes or accepts:
``base_link`` becomes ``<frame_prefix>base_link`` (:func:`prefixed_frame`).

Example:
    >>> from arm2r.ik import KinematicsConfig
    >>> from arm2r.model import ArmParams
    >>> from arm2r.urdf import robot_description
    >>> source = ModelSource(KinematicsConfig.from_values)
    >>> source.offer(robot_description(ArmParams(l1=1.2)), {}).arm.l1
    1.2
    >>> source.offer('<robot/>', {})
    "robot_description: joint 'joint1' found 0 times (expected once)"
    >>> source.build({}).arm.l1, source.error is None
    (1.2, True)
    >>> source.build({'model_source': 'parameters'}).arm.l1, source.error
    (1.0, 'model_source parameters and robot_description differ: models differ: l1 1.0 vs 1.2, \
r1 0.5 vs 0.6, I1 0.08333333333333333 vs 0.12')
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Mapping
from typing import Any, Generic, Protocol, TypeVar

from arm2r.model import ArmParams
from arm2r.params import ParamSpec
from arm2r.urdf import URDF_FIELDS, arm_params_from_urdf, model_mismatch

#: Values of ``model_source``: the robot_description topic (parameters until one arrives) or the
#: node's own arm parameters.
MODEL_SOURCES = ('robot_description', 'parameters')
#: Longest ``frame_prefix`` (a namespace and a '/').
MAX_FRAME_PREFIX_CHARS = 200
_FRAME_PREFIX = re.compile(r'([A-Za-z_][A-Za-z0-9_]*/)*')

#: The parameters kinematics and the controller add for the model source and the frames.
PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('model_source', 'robot_description',
              'arm model: robot_description (the URDF on robot_description; the parameters '
              "until one arrives; gravity always the parameter) or parameters (this node's "
              'own; a different robot_description is an ERROR)', choices=MODEL_SOURCES),
    ParamSpec('frame_prefix', '',
              "prefix of every frame published or accepted: base_link -> <frame_prefix>"
              "base_link (e.g. 'left_arm/')", read_only=True),
)


class _Config(Protocol):
    arm: ArmParams
    joint_names: tuple[str, str]


ConfigT = TypeVar('ConfigT', bound=_Config)


def check_frame_prefix(prefix: str) -> str:
    """``prefix`` if it is '' or ROS name tokens each followed by '/', else ValueError.

    Example:
        >>> check_frame_prefix('left_arm/')
        'left_arm/'
        >>> check_frame_prefix('left arm')
        Traceback (most recent call last):
        ...
        ValueError: parameter 'frame_prefix' = 'left arm' must be '' or names each followed \
by '/' (e.g. 'left_arm/')
    """
    if len(prefix) > MAX_FRAME_PREFIX_CHARS or not _FRAME_PREFIX.fullmatch(prefix):
        raise ValueError(f"parameter 'frame_prefix' = {prefix[:60]!r} must be '' or names each "
                         "followed by '/' (e.g. 'left_arm/')")
    return prefix


def prefixed_frame(prefix: str, frame: str = 'base_link') -> str:
    """The frame a node with ``frame_prefix`` = ``prefix`` publishes and accepts for ``frame``.

    Example:
        >>> prefixed_frame('left_arm/'), prefixed_frame('')
        ('left_arm/base_link', 'base_link')
    """
    return f'{check_frame_prefix(prefix)}{frame}'


class ModelSource(Generic[ConfigT]):
    """A node's config with its arm model from ``robot_description`` or from its parameters.

    Args:
        build: the node's config builder (parameter values -> config, ValueError naming the
            parameter for invalid values); its config has ``arm`` and ``joint_names``.

    ``values['model_source']`` (default 'robot_description') chooses; :meth:`build` is the
    builder to bind to the node's parameters, :meth:`offer` takes a received description.
    """

    def __init__(self, build: Callable[[Mapping[str, Any]], ConfigT]) -> None:
        self._build = build
        #: The URDF fields of the last accepted description (None: none accepted yet).
        self.fields: dict[str, float] | None = None
        #: Descriptions accepted and refused.
        self.accepted = 0
        self.refused = 0
        #: :func:`arm2r.urdf.model_mismatch` of the parameters' model against the last accepted
        #: description's (None: they agree, or no description yet).
        self.mismatch: str | None = None
        #: The model_source of the last built config.
        self.source = MODEL_SOURCES[0]

    def build(self, values: Mapping[str, Any]) -> ConfigT:
        """The config of parameter ``values`` with the model chosen by ``model_source``;
        ValueError (naming the parameter) if the values, or the values with the description in
        force, are invalid."""
        source = values.get('model_source', MODEL_SOURCES[0])
        if source not in MODEL_SOURCES:
            raise ValueError(f"parameter 'model_source' = {source!r} is not one of "
                             + ', '.join(MODEL_SOURCES))
        check_frame_prefix(values.get('frame_prefix', ''))
        own = self._build(values)
        config = own
        if self.fields is not None:
            if source == MODEL_SOURCES[0]:
                try:
                    config = self._build({**values, **self.fields})
                except ValueError as err:
                    raise ValueError(f'{err} (with the robot_description model)') from None
            # the description's fields over the parameters' arm: no cross-field check of the
            # node's, so a description never blocks a parameter change in parameters mode
            self.mismatch = model_mismatch(own.arm, dataclasses.replace(own.arm, **self.fields))
        self.source = source
        return config

    def offer(self, text: str, values: Mapping[str, Any]) -> ConfigT | str:
        """The config with the description ``text`` in force (it is kept), or the reason it is
        refused (short, one line; the model in force is kept). In ``parameters`` mode a valid
        description only updates :attr:`mismatch`."""
        names = self._build(values).joint_names
        try:
            arm = arm_params_from_urdf(text, names)
            fields = {name: float(getattr(arm, name)) for name in URDF_FIELDS}
        except ValueError as err:
            self.refused += 1
            return str(err).replace('\n', ' ')
        previous = self.fields
        self.fields = fields
        try:
            config = self.build(values)
        except ValueError as err:
            self.fields = previous
            self.refused += 1
            return f'robot_description refused: {err}'.replace('\n', ' ')
        self.accepted += 1
        return config

    def status(self) -> dict[str, Any]:
        """/diagnostics key/values: the source in use and the mismatch."""
        if self.source == MODEL_SOURCES[1]:
            model = 'parameters'
        else:
            model = 'robot_description' if self.fields is not None else \
                'parameters (no robot_description received yet)'
        return {'model': model, 'robot_descriptions': self.accepted,
                'model_mismatch': self.mismatch or 'none'}

    @property
    def error(self) -> str | None:
        """The /diagnostics ERROR message while the node computes with its parameters and the
        graph's robot_description differs from them (None otherwise)."""
        if self.source == MODEL_SOURCES[1] and self.mismatch is not None:
            return f'model_source parameters and robot_description differ: {self.mismatch}'
        return None


__all__ = ['MAX_FRAME_PREFIX_CHARS', 'MODEL_SOURCES', 'PARAMETERS', 'ModelSource',
           'check_frame_prefix', 'prefixed_frame']
