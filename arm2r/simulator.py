"""The 2R arm simulator without ROS: state, publish periods, watchdog, lockstep answers.

:class:`Simulator` holds the arm's state (relative angles q in rad, qd in rad/s, plain floats)
and sim time (integer ns, :mod:`arm2r.stamps`); it has no clock of its own. Its caller (the
``dynamics_node``, or a test) says when a command arrives, when a lockstep timeout expired, when
to advance, reset, pause or step; each such method returns whether a new state is due for
publication (``t_ns``, ``q1 q2 qd1 qd2``, ``tau1 tau2``). :class:`Pacer` is the free-running
schedule (which periods are due at a wall time, which were missed; :meth:`Simulator.run_tick`
integrates a tick's). :class:`DynamicsConfig` validates the simulator's parameters
(:data:`PARAMETERS` plus the arm's). :class:`RateMeter` judges the achieved real-time factor
against the configured one.

Physics: a *publish period* is ``steps_per_publish`` physics steps of ``dt``, each
:func:`arm2r.dynamics.physics_step_scalar` (torque saturated to ``tau_max``, one ``rk4`` or
``symplectic_euler`` step, the hard stops), the step :func:`arm2r.dynamics.simulate` repeats,
so the published trajectory equals ``simulate``'s. The torque is held over a whole period: a
command acts from the start of the next one. Period k is stamped ``k * period_ns`` (plus one
period per reset). The behaviour is the contract of ``docs/NODES.md#dynamics``.

Example (free fall from the default initial state, two periods of 10 ms):
    >>> sim = Simulator(DynamicsConfig.from_values({}))
    >>> sim.advance(), sim.advance(), sim.t_ns
    (True, True, 20000000)
    >>> sim.q1 < 0.3  # link 1 fell
    True
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from arm2r import dynamics
from arm2r.model import ArmParams
from arm2r.params import ARM_PARAMETERS, ParamSpec, arm_params_from_values, check_values
from arm2r.stamps import NS_PER_S, format_seconds, seconds_to_ns
from arm2r.urdf import robot_description

#: Longest stretch of wall time the free-running pacer catches up in one timer tick.
MAX_CATCH_UP_WALL_S = 0.1
#: Longest one pace tick integrates (s of wall time) before it returns to the executor: when a
#: period costs more wall time than the pace gives it (a high real_time_factor), commands,
#: services and /diagnostics still run between ticks, and the pace is re-anchored.
MAX_TICK_WALL_S = 0.05
#: Shortest wall period of the free-running pacer (beyond ~1 kHz a timer only costs CPU: the
#: catch-up integrates several periods per tick instead).
MIN_PACE_PERIOD_S = 0.001
#: Bound of physics steps per publish period (a lockstep cycle integrates them in one callback).
MAX_STEPS_PER_PUBLISH = 100_000
#: Published stamps a tagged command may answer: the last this many (lockstep; free-running:
#: at least this many, see :func:`recent_stamps`). Any other stamp is a foreign answer.
RECENT_STAMPS = 64
#: Free-running: the stamps of this much wall time at the pace are kept (a controller that far
#: behind still answers this simulator's states), ...
RECENT_WALL_S = 0.5
#: ... but at most this many (the set of kept stamps stays small at any real_time_factor).
MAX_RECENT_STAMPS = 4096
#: The most characters of a source name quoted in a rejection reason (two fit in 200).
SOURCE_CHARS_IN_REASON = 50

PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('dt', 0.001, 'physics step (a whole number of nanoseconds)', 's', 1e-6, 0.1),
    ParamSpec('publish_rate', 100.0,
              'joint_states rate in sim time; 1/publish_rate must be a whole multiple of dt',
              'Hz', 0.1, 1e5),
    ParamSpec('real_time_factor', 1.0, 'free-running pace: sim seconds per wall second', '',
              0.01, 1000.0),
    ParamSpec('lockstep', False,
              'advance one publish period per valid command (event-driven closed loop)'),
    ParamSpec('lockstep_timeout', 0.05,
              'lockstep: advance anyway after this much wall time without a valid command', 's',
              1e-4, 60.0),
    ParamSpec('command_timeout', 0.5,
              'watchdog: zero torque after this much sim time without a valid command', 's',
              1e-6, 1e6),
    ParamSpec('publish_clock', True, 'publish /clock with the sim time (read-only)',
              read_only=True),
    ParamSpec('joint_names', ['joint1', 'joint2'],
              'names of the joints in joint_states (read-only)',
              length=2, read_only=True),
    ParamSpec('initial_positions', [0.3, 0.9],
              'joint positions at start and after ~/reset (inside the joint limits)', 'rad',
              -100.0, 100.0, length=2),
    ParamSpec('initial_velocities', [0.0, 0.0], 'joint velocities at start and after ~/reset',
              'rad/s', -1e3, 1e3, length=2),
    ParamSpec('integrator', 'rk4', 'integration method', choices=('rk4', 'symplectic_euler')),
)

#: Every parameter of the simulator: the arm model's and its own.
ALL_PARAMETERS: tuple[ParamSpec, ...] = ARM_PARAMETERS + PARAMETERS


@dataclass(frozen=True)
class DynamicsConfig:
    """The validated configuration of the simulator (all parameters, SI units).

    Derived values: ``dt_ns`` (dt in integer ns), ``steps_per_publish`` (physics steps per
    publish period), ``period_ns`` (publish period in ns), ``command_timeout_ns``.

    Example:
        >>> c = DynamicsConfig.from_values({'dt': 0.002, 'publish_rate': 50.0})
        >>> c.steps_per_publish, c.period_ns, c.arm.l1
        (10, 20000000, 1.0)
        >>> DynamicsConfig.from_values({'publish_rate': 300.0})
        Traceback (most recent call last):
        ...
        ValueError: parameter 'publish_rate' = 300.0 Hz: its period 1/300.0 s is 3.333 physics \
steps of dt = 0.001 s; it must be a whole number of steps (e.g. publish_rate 333.333 or 250 Hz)

    """

    arm: ArmParams
    dt: float
    publish_rate: float
    real_time_factor: float
    lockstep: bool
    lockstep_timeout: float
    command_timeout: float
    publish_clock: bool
    joint_names: tuple[str, str]
    initial_positions: tuple[float, float]
    initial_velocities: tuple[float, float]
    integrator: str
    dt_ns: int
    steps_per_publish: int
    period_ns: int

    @property
    def command_timeout_ns(self) -> int:
        """The watchdog's ``command_timeout`` in integer ns of sim time."""
        return seconds_to_ns(self.command_timeout)

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> DynamicsConfig:
        """Validate parameter values (missing ones take defaults); raise ValueError naming one."""
        arm = arm_params_from_values(values)
        v = check_values(PARAMETERS, values)
        dt = v['dt']
        dt_ns = seconds_to_ns(dt)
        if abs(dt_ns - dt * NS_PER_S) > 1e-3:
            raise ValueError(f"parameter 'dt' = {dt!r} s must be a whole number of nanoseconds "
                             f'(sim time is kept in integer ns)')
        rate = v['publish_rate']
        ratio = 1.0 / (rate * dt)
        steps = round(ratio)
        if steps < 1 or abs(ratio - steps) > 1e-9 * ratio:
            near = [k for k in (math.floor(ratio), math.floor(ratio) + 1) if k >= 1]
            hint = ' or '.join(f'{1.0 / (k * dt):.6g}' for k in near)
            raise ValueError(
                f"parameter 'publish_rate' = {rate!r} Hz: its period 1/{rate!r} s is "
                f'{ratio:.4g} physics steps of dt = {dt!r} s; it must be a whole number of '
                f'steps (e.g. publish_rate {hint} Hz)')
        if steps > MAX_STEPS_PER_PUBLISH:
            raise ValueError(
                f"parameter 'publish_rate' = {rate!r} Hz is {steps} physics steps of dt = "
                f'{dt!r} s per publish period; at most {MAX_STEPS_PER_PUBLISH} are allowed')
        q0 = tuple(v['initial_positions'])
        limits = ((arm.q1_min, arm.q1_max), (arm.q2_min, arm.q2_max))
        for i, (q, (lo, hi)) in enumerate(zip(q0, limits, strict=True)):
            if not lo <= q <= hi:
                raise ValueError(
                    f"parameter 'initial_positions' = {list(q0)!r}: joint {i + 1} position "
                    f'{q!r} rad is outside its limits [q{i + 1}_min, q{i + 1}_max] = '
                    f'[{lo!r}, {hi!r}] rad')
        return cls(
            arm=arm, dt=dt, publish_rate=rate, real_time_factor=v['real_time_factor'],
            lockstep=v['lockstep'], lockstep_timeout=v['lockstep_timeout'],
            command_timeout=v['command_timeout'], publish_clock=v['publish_clock'],
            joint_names=tuple(v['joint_names']), initial_positions=q0,
            initial_velocities=tuple(v['initial_velocities']), integrator=v['integrator'],
            dt_ns=dt_ns, steps_per_publish=steps, period_ns=steps * dt_ns)


def recent_stamps(config: DynamicsConfig) -> int:
    """How many of its latest published stamps the simulator recognises in an answer tag.

    Lockstep: :data:`RECENT_STAMPS` (an answer more than a few periods late is useless there).
    Free-running: the periods of ``RECENT_WALL_S`` of wall time at the pace, ``RECENT_WALL_S *
    real_time_factor / period`` (a controller answers in wall time), clamped to
    [RECENT_STAMPS, MAX_RECENT_STAMPS].

    Example (100 Hz: 64; 1 kHz at 10x real time: 5000 periods in 0.5 s, clamped):
        >>> recent_stamps(DynamicsConfig.from_values({}))
        64
        >>> recent_stamps(DynamicsConfig.from_values({'publish_rate': 1000.0,
        ...                                           'real_time_factor': 10.0}))
        4096
    """
    if config.lockstep:
        return RECENT_STAMPS
    periods = math.ceil(RECENT_WALL_S * config.real_time_factor * NS_PER_S / config.period_ns)
    return min(MAX_RECENT_STAMPS, max(RECENT_STAMPS, periods))


class CommandRefusedError(ValueError):
    """A well-formed command the simulator refuses: another commanding source's, or an answer
    to a state it did not publish. Its text is the rejection reason; ``alarm``: the first
    refusal of another source after a :meth:`Simulator.health` period without one (report it
    at once)."""

    def __init__(self, reason: str, alarm: bool = False) -> None:
        super().__init__(reason)
        self.alarm = alarm


def _source_name(source: str | None) -> str:
    if source is None:
        return 'none yet'
    if not source:
        return 'untagged commands'
    if len(source) > SOURCE_CHARS_IN_REASON:
        source = source[:SOURCE_CHARS_IN_REASON - 3] + '...'
    return f"'{source}'"


class Simulator:
    """The arm integrated one publish period at a time, in sim time (integer ns).

    State after each method: ``t_ns`` (stamp of the last state due for publication), ``q1 q2``
    (rad, relative angles), ``qd1 qd2`` (rad/s), ``tau1 tau2`` (N m, the torque applied over the
    period that ended at ``t_ns``: after saturation and the watchdog; zero at t = 0 and after a
    reset). Methods that can produce a new state return True when they did.

    * **Watchdog** (sim time, resolution one period): at the start of a period, if the last valid
      command (or the start / last reset, when there was none) is ``command_timeout`` or more
      old, the torque is zero. Entering that state logs one warning per episode
      (``watchdog_timed_out``); the next command ends the episode (one info log).
    * **Lockstep** (``config.lockstep``): :meth:`command` advances a period when it answers the
      state last published. A tagged command (``answers_ns`` given) answers the state with that
      stamp: a late or stale tag is held as the torque, counted (``late_answers``), and
      advances nothing. An untagged one answers the last state, except that after a
      :meth:`lockstep_timeout` that followed an answered state the next untagged command is
      taken for the late answer and skipped (a lost answer costs one timeout, never a stall).
    * **One commanding source** (both modes): a command names its source (``''``: untagged).
      The source of the first valid command is adopted; while it has commanded within
      ``command_timeout`` of sim time, a command of any other source raises
      :class:`CommandRefusedError` and changes nothing (``other_source_commands``). After that much
      silence the next valid command's source is adopted (one info log).
    * **Foreign answers** (both modes): a tagged command naming a stamp that is not among the
      last :func:`recent_stamps` this simulator published (a replay's, another simulator's, a
      future one) raises :class:`CommandRefusedError` and changes nothing (``foreign_answers``).
    * **Pause**: nothing advances but :meth:`step_paused`; a lockstep answer received while
      paused is integrated at un-pause.
    * A period whose state would be non-finite is dropped: the state before it is kept, the
      simulator pauses, ``internal_errors`` counts it and ``fault`` says what happened.

    ``log`` is a logger (``logging.Logger`` or rclpy's) for the watchdog and fault messages;
    ``source`` names the command input in them.
    """

    def __init__(self, config: DynamicsConfig, log: Any = None,
                 source: str = 'the command input') -> None:
        self.log = log if log is not None else logging.getLogger(__name__)
        self.source = source
        self.config = config
        self._load(config)
        self.q1, self.q2 = config.initial_positions
        self.qd1, self.qd2 = config.initial_velocities
        self.tau1 = self.tau2 = 0.0
        self.t_ns = 0
        self.paused = False
        #: the last failure (non-finite state), or '' if none
        self.fault = ''
        # counters (diagnostics)
        self.physics_steps = 0
        self.periods = 0
        self.commands = 0
        self.watchdog_trips = 0
        self.lockstep_timeouts = 0
        self.late_answers = 0  # lockstep: tagged commands answering a superseded state
        self.other_source_commands = 0
        self.foreign_answers = 0
        self.resets = 0
        self.internal_errors = 0
        #: the commanding source obeyed ('' untagged), None before the first valid command
        self.commanding_source: str | None = None
        #: the source of the last command refused as another source's
        self.refused_source = ''
        self._refusals_seen = 0  # other_source_commands at the last health()
        self._refusing = False  # health() saw refusals in its period
        self._source_ns = 0  # sim time of the adopted source's last valid command
        # The stamps published lately: a deque in publication order and a set for O(1) lookup.
        self._recent_order: deque[int] = deque(maxlen=recent_stamps(config))
        self._recent: set[int] = set()
        self._published(0)
        # Held command (N m, saturated by each physics step with the arm of that step).
        self._cmd1 = self._cmd2 = 0.0
        self.has_command = False
        self._cmd_ns = 0  # sim time of the last valid command, or of the start / last reset
        self.watchdog_timed_out = False
        self._answered = False  # lockstep: a command answered the last state while paused
        # lockstep: a state was left unanswered (a timeout advanced over it); its late answer
        # must not advance the loop again, or every command would from then on answer the state
        # before the last one (one period more delay).
        self._skip_late_answer = False
        # ... but only if the loop was live: the state before the timed-out one was answered by
        # a command. Otherwise (start-up: the first state goes out before any controller exists;
        # a dead controller) no late answer is coming, and skipping would stall every cycle.
        self._advanced_by_command = False

    # ----------------------------------------------------------------- configuration

    def _load(self, cfg: DynamicsConfig) -> None:
        """Copy what the per-period path needs into plain attributes."""
        self._arm = cfg.arm
        self._dt = cfg.dt
        self._dt_ns = cfg.dt_ns
        self._steps = cfg.steps_per_publish
        self._period_ns = cfg.period_ns
        self._timeout_ns = cfg.command_timeout_ns
        self._method = cfg.integrator
        self.lockstep = cfg.lockstep

    def configure(self, config: DynamicsConfig) -> None:
        """Use a new (validated) configuration: the arm from the next physics step, dt /
        publish rate / integrator / command_timeout from the next period, ``initial_*`` at the
        next reset."""
        self.config = config
        self._load(config)
        size = recent_stamps(config)
        if size != self._recent_order.maxlen:
            self._recent_order = deque(self._recent_order, maxlen=size)  # keeps the newest
            self._recent = set(self._recent_order)

    def check_limits(self, config: DynamicsConfig) -> None:
        """Raise ValueError if the current state is outside ``config``'s joint limits (a runtime
        limit change must not make the hard stop jump the arm to the new limit)."""
        arm = config.arm
        for i, q, lo, hi in ((1, self.q1, arm.q1_min, arm.q1_max),
                             (2, self.q2, arm.q2_min, arm.q2_max)):
            if not lo <= q <= hi:
                bound, value = (f'q{i}_min', lo) if q < lo else (f'q{i}_max', hi)
                raise ValueError(
                    f"parameter '{bound}' = {value!r} rad would put the current joint {i} "
                    f'position {q!r} rad outside the joint limits [{lo!r}, {hi!r}] rad (move '
                    f'the arm inside them first)')

    def _published(self, t_ns: int) -> None:
        """Remember ``t_ns`` as a published stamp (the oldest kept one is forgotten)."""
        order = self._recent_order
        if len(order) == order.maxlen:
            self._recent.discard(order[0])
        order.append(t_ns)
        self._recent.add(t_ns)

    @property
    def period_ns(self) -> int:
        """The publish period (ns of sim time) of the next period."""
        return self._period_ns

    @property
    def watchdog_state(self) -> str:
        """The watchdog in words, for diagnostics."""
        if self.watchdog_timed_out:
            return 'timed out: zero torque'
        return 'ok' if self.has_command else 'no command yet'

    @property
    def source_text(self) -> str:
        """The commanding source obeyed, in words, for diagnostics."""
        source = self.commanding_source
        return 'none yet' if source is None else source or 'untagged'

    def health(self) -> tuple[list[str], list[str]]:
        """``(errors, warnings)`` for diagnostics, once per status period: a non-finite state
        (since it happened), commands of another source refused in the period since the last
        call (naming both sources), the watchdog."""
        errors, warnings = [], []
        if self.internal_errors:
            errors.append('the state became non-finite: paused (check dt)')
        self._refusing = self.other_source_commands > self._refusals_seen
        self._refusals_seen = self.other_source_commands
        if self._refusing:
            errors.append(f'another commanding source: {_source_name(self.refused_source)} '
                          f'refused, {_source_name(self.commanding_source)} obeyed')
        if self.watchdog_timed_out:
            warnings.append('watchdog: no command, applying zero torque')
        return errors, warnings

    @property
    def robot_description(self) -> str:
        """The URDF of the arm in use (:func:`arm2r.urdf.robot_description` of the config's
        arm and joint names): the graph's one model source, published on robot_description."""
        return robot_description(self.config.arm, self.config.joint_names)

    def counters(self) -> dict[str, int | str]:
        """The counts since the start (and the watchdog state), by diagnostics key."""
        return {
            'physics_steps': self.physics_steps, 'publish_periods': self.periods,
            'watchdog': self.watchdog_state, 'watchdog_trips': self.watchdog_trips,
            'lockstep_timeouts': self.lockstep_timeouts, 'late_answers': self.late_answers,
            'commands': self.commands, 'commanding_source': self.source_text,
            'other_source_commands': self.other_source_commands,
            'foreign_answers': self.foreign_answers, 'resets': self.resets,
            'internal_errors': self.internal_errors,
        }

    # ----------------------------------------------------------------- inputs

    def command(self, tau1: float, tau2: float, answers_ns: int | None = None,
                source: str = '') -> bool:
        """A command ``[tau1, tau2]`` (N m, finite; ValueError otherwise) from ``source`` ('':
        untagged) arrived at the current sim time, answering the state stamped ``answers_ns``
        (None: untagged).

        Refused (:class:`CommandRefusedError`, nothing changes) when it answers a stamp this
        simulator did not publish lately, or comes from another source than the one obeyed
        (see the class docstring). Otherwise held as the torque from the next period; in
        lockstep it advances one period if it is the answer to the last state and not paused;
        returns True when it did (a new state to publish).
        """
        if not (math.isfinite(tau1) and math.isfinite(tau2)):
            raise ValueError(f'non-finite effort: [{tau1}, {tau2}]')
        if answers_ns is not None and answers_ns not in self._recent:
            self.foreign_answers += 1
            raise CommandRefusedError(
                f'foreign answer: stamp {format_seconds(answers_ns)} is not among the latest '
                f'joint states this simulator published (the last {self._recent_order.maxlen}'
                f' are kept; now {format_seconds(self.t_ns)}): a replayed or another '
                f"simulator's state")
        if source != self.commanding_source:
            self._adopt(source)
        self._source_ns = self.t_ns
        self._cmd1 = tau1
        self._cmd2 = tau2
        self._cmd_ns = self.t_ns
        self.has_command = True
        self.commands += 1
        if self.watchdog_timed_out:
            self.watchdog_timed_out = False
            self.log.info(f'watchdog: commands resumed at t = {format_seconds(self.t_ns)}')
        if not self.lockstep:
            return False
        if answers_ns is not None:
            # Tagged: no guessing; only the answer to the state last published advances.
            self._skip_late_answer = False
            if answers_ns != self.t_ns:
                self.late_answers += 1
                return False
        elif self._skip_late_answer:
            # If this was in fact the answer to the new state (the late one was lost), the next
            # timeout advances without arming the skip again: one timeout lost, never a stall.
            self._skip_late_answer = False
            return False
        if self.paused:
            self._answered = True
            return False
        self._advanced_by_command = True
        return self.advance()

    def _adopt(self, source: str) -> None:
        """Obey ``source`` if the one obeyed was silent for ``command_timeout`` of sim time (or
        there was none); else raise CommandRefusedError naming both."""
        old = self.commanding_source
        silent = self.t_ns - self._source_ns
        if old is not None and silent < self._timeout_ns:
            alarm = not self._refusing and self.other_source_commands == self._refusals_seen
            self.other_source_commands += 1
            self.refused_source = source
            raise CommandRefusedError(
                f'another commanding source: {_source_name(source)} is not obeyed, '
                f'{_source_name(old)} is (it commanded {format_seconds(silent)} ago; '
                f'command_timeout {format_seconds(self._timeout_ns)})', alarm)
        self.commanding_source = source
        why = 'the first valid command' if old is None else (
            f'{_source_name(old)} silent for {format_seconds(silent)}')
        self.log.info(f'commanding source: obeying {_source_name(source)} ({why})')

    def lockstep_timeout(self) -> bool:
        """No answer to the last state within the lockstep timeout: advance with the held
        torque anyway (True when a state is due; nothing happens while paused)."""
        if self.paused:
            return False
        self.lockstep_timeouts += 1
        self._skip_late_answer = self._advanced_by_command
        self._advanced_by_command = False
        return self.advance()

    # ----------------------------------------------------------------- physics

    def advance(self, publish: bool = True) -> bool:
        """Integrate one publish period with the held torque (after the watchdog), whether
        paused or not: the caller paces it (free-running timer, :meth:`step_paused`).

        True: ``t_ns`` moved one period on and the new state is due (``publish`` False: the
        state of a missed slot, integrated and not published, so its stamp is no answer a
        command may name; see :meth:`run_tick`). False: the state became non-finite; the state
        before the period is kept, the simulator paused (``fault``).
        """
        t_ns = self.t_ns
        if self.has_command and t_ns - self._cmd_ns < self._timeout_ns:
            tau1 = self._cmd1
            tau2 = self._cmd2
        else:
            tau1 = tau2 = 0.0
            if not self.watchdog_timed_out and t_ns - self._cmd_ns >= self._timeout_ns:
                self.watchdog_timed_out = True
                self.watchdog_trips += 1
                self.log.warning(
                    f'watchdog: no valid command on {self.source} for '
                    f'{format_seconds(t_ns - self._cmd_ns)} of sim time (command_timeout '
                    f'{format_seconds(self._timeout_ns)}): applying zero torque')
        q1, q2, qd1, qd2 = self.q1, self.q2, self.qd1, self.qd2
        p = self._arm
        dt = self._dt
        method = self._method
        n = self._steps
        step = dynamics.physics_step_scalar
        applied1 = applied2 = 0.0
        try:
            for _ in range(n):
                q1, q2, qd1, qd2, applied1, applied2 = step(p, q1, q2, qd1, qd2, tau1, tau2,
                                                            dt, method)
        except ValueError as err:  # the kernels refuse to return a diverged (non-finite) state
            return self._fail(f'physics step failed after t = {format_seconds(t_ns)}: {err}')
        if not math.isfinite(q1 + q2 + qd1 + qd2):
            return self._fail(f'the state became non-finite after t = {format_seconds(t_ns)}')
        self.q1, self.q2, self.qd1, self.qd2 = q1, q2, qd1, qd2
        self.tau1 = applied1
        self.tau2 = applied2
        self.t_ns = t_ns + n * self._dt_ns
        if publish:
            self._published(self.t_ns)
        self.physics_steps += n
        self.periods += 1
        self._answered = False
        return True

    def run_tick(self, skip: int, due: int, publish: Callable[[], object], deadline: float,
                 clock: Callable[[], float]) -> bool:
        """Free-running: integrate the periods of one pace tick (:meth:`Pacer.take`): first
        ``skip`` periods of missed slots, integrated and not published (the catch-up rule,
        ``docs/NODES.md#dynamics``), then ``due`` periods, ``publish()`` called after each
        (the caller publishes ``t_ns`` and the state).

        Stops early when ``clock()`` (s) passes ``deadline`` after a period, or when a period
        fails (non-finite: the simulator pauses, see :meth:`advance`); either way the last
        state integrated is published if it was not, so no tick ends on an unpublished state.
        Returns False when it stopped early (the pace must then slip, :meth:`Pacer.slip`).
        """
        pending = False  # a missed slot's state integrated and not yet published
        complete = True
        for i in range(skip + due):
            missed = i < skip
            if not self.advance(publish=not missed):
                complete = False
                break
            if missed:
                pending = True
            else:
                pending = False
                publish()
            if clock() > deadline:
                complete = i == skip + due - 1
                break
        if pending:
            self._published(self.t_ns)
            publish()
        return complete

    def _fail(self, what: str) -> bool:
        self.internal_errors += 1
        self.fault = what
        self.log.error(f'{what}: nothing published, the state before the period is kept and '
                       f'the simulation is paused (check dt for this model)')
        self.paused = True
        return False

    # ----------------------------------------------------------------- reset, pause, step

    def reset(self) -> None:
        """Back to the initial state; sim time moves forward one period (not integrated), the
        held command is dropped (zero torque until the next one, watchdog episode restarted).
        The reset state is always due for publication (also while paused)."""
        cfg = self.config
        self.q1, self.q2 = cfg.initial_positions
        self.qd1, self.qd2 = cfg.initial_velocities
        self.tau1 = self.tau2 = 0.0
        self.t_ns += self._period_ns
        self._published(self.t_ns)
        self.has_command = False
        self._cmd1 = self._cmd2 = 0.0
        self._cmd_ns = self.t_ns
        self.watchdog_timed_out = False
        self.resets += 1
        self._answered = False

    def set_paused(self, paused: bool) -> bool:
        """Pause or resume. True when resuming integrated the period a lockstep command
        answered while paused (a new state is due)."""
        if paused == self.paused:
            return False
        self.paused = paused
        if paused or not (self.lockstep and self._answered):
            return False
        return self.advance()

    def step_paused(self) -> bool:
        """One period while paused (True: a new state is due). Does nothing (False) when not
        paused, or fails as :meth:`advance` does."""
        if not self.paused:
            return False
        return self.advance()


class Pacer:
    """The free-running schedule: which publish periods are due at a wall time, which of them
    were missed, and where the pace timer ticks.

    Anchored at wall time ``a`` (s, any monotonic clock), period k (k = 1, 2, ...) is due at its
    *slot* ``a + k period_s / real_time_factor``; its state is stamped ``k`` periods of sim time
    after the anchor's, whenever it is published (an absolute schedule: a late tick does not
    move the stamps or the later slots). The pace timer ticks on the grid ``a + j
    wall_period_s`` (one period, or several at a high factor: ``MIN_PACE_PERIOD_S``).

    :meth:`take` at a tick's wall time ``now`` hands out the periods due and not yet taken as
    ``(skip, due, lagging)``: ``skip`` are those of slots that were due by the previous grid
    tick (missed: that tick did not run in time), ``due`` the rest, this tick's own. The
    catch-up rule (ros2_control's controller_manager on an overrun): missed slots are
    integrated but not published, the state of the latest slot is, and the grid keeps its
    phase. At most ``MAX_CATCH_UP_WALL_S`` of wall time worth is handed out at once; beyond it
    ``lagging`` is True and the pace must :meth:`slip` (the achieved factor drops) instead of
    integrating a long stall.

    Example (10 ms periods at real time, anchored at 100 s):
        >>> pacer = Pacer(0.01, 1.0, now=100.0)
        >>> pacer.take(100.0102)  # tick 1, 0.2 ms late: slot 1, published
        (0, 1, False)
        >>> pacer.take(100.0351)  # tick 3, 5 ms late; tick 2 never ran: slot 2 missed
        (1, 1, False)
        >>> pacer.take(101.0)  # 97 due, at most 0.1 s = 10 periods, then slip
        (9, 1, True)
    """

    def __init__(self, period_s: float, real_time_factor: float, now: float) -> None:
        self.period_s = period_s
        self.real_time_factor = real_time_factor
        #: the most periods :meth:`take` hands out at once
        self.most = max(1, int(MAX_CATCH_UP_WALL_S * real_time_factor / period_s))
        # slots per wall second, and the timer's grid period
        self._rate = real_time_factor / period_s
        self._tick = self.wall_period_s
        self.anchor(now)

    @property
    def wall_period_s(self) -> float:
        """The pace timer's period (s of wall time): one publish period, at least
        ``MIN_PACE_PERIOD_S``."""
        return max(self.period_s / self.real_time_factor, MIN_PACE_PERIOD_S)

    def anchor(self, now: float) -> None:
        """Start the schedule at wall time ``now`` (the pace timer is armed just after)."""
        self._wall = now
        self._taken = 0

    def slip(self, now: float) -> None:
        """The pace fell behind (a tick cut short or ``lagging``): drop the periods still due
        and count anew from the grid tick at or before ``now``, keeping the grid's phase."""
        ticks = math.floor((now - self._wall) / self._tick + _SLOT_SLACK)
        self.anchor(self._wall + max(ticks, 0) * self._tick)

    def _slots(self, elapsed: float) -> int:
        """Slots due ``elapsed`` s of wall time after the anchor."""
        return math.floor(elapsed * self._rate + _SLOT_SLACK)

    def take(self, now: float) -> tuple[int, int, bool]:
        """``(skip, due, lagging)`` at wall time ``now``: integrate ``skip`` periods without
        publishing them, then ``due`` published ones; if ``lagging``, more were due than the
        catch-up bound: call :meth:`slip` once they are integrated."""
        elapsed = now - self._wall
        total = self._slots(elapsed) - self._taken
        if total <= 0:
            return 0, 0, False
        if total > self.most:
            self._taken += self.most
            return self.most - 1, 1, True
        previous_tick = (math.floor(elapsed / self._tick + _SLOT_SLACK) - 1) * self._tick
        skip = min(max(self._slots(previous_tick) - self._taken, 0), total - 1)
        self._taken += total
        return skip, total - skip, False


#: Rounding slack of the schedule's floor divisions (in periods): a tick exactly on its slot
#: counts the slot as due whatever the last bits of the float arithmetic say.
_SLOT_SLACK = 1e-9


#: The achieved real-time factor is too slow below this fraction of ``real_time_factor``.
RATE_WARN_FRACTION = 0.9
#: :class:`RateMeter` judges windows of at least this many publish periods (the pacer's one
#: period of granularity at each end is then at most a 4 % error, inside the 10 % margin) ...
RATE_WINDOW_PERIODS = 50
#: ... and at least this much wall time (s).
RATE_WINDOW_S = 0.5


class RateMeter:
    """The achieved real-time factor, ``(t_ns - t0_ns) / 1e9 / (now - wall0)`` (sim s per wall
    s), judged against the free-running pace.

    A window runs from the last :meth:`restart` or judgement; :meth:`sample` judges it once it
    is at least ``RATE_WINDOW_S`` and ``RATE_WINDOW_PERIODS`` publish periods of wall time long
    (shorter ones, e.g. an on-demand /diagnostics right after the last, are reported but not
    judged): ``slow`` when the factor is below ``RATE_WARN_FRACTION * target``. ``target`` None
    (lockstep, paused) judges nothing. ``now`` is any monotonic clock in s.

    Example (10 ms periods at 2x real time: 0.5 s windows; 0.6 s of sim time in 0.5 s is 1.2x):
        >>> meter = RateMeter(0.01, 2.0, now=0.0, t_ns=0)
        >>> meter.sample(0.25, 500_000_000)  # 0.25 s: too short to judge
        (2.0, False)
        >>> meter.sample(0.5, 600_000_000)
        (1.2, True)
    """

    def __init__(self, period_s: float, target: float | None, now: float, t_ns: int) -> None:
        self.factor = 0.0
        self.slow = False
        self.restart(period_s, target, now, t_ns)

    def restart(self, period_s: float, target: float | None, now: float, t_ns: int) -> None:
        """A new window from (``now``, ``t_ns``) at a new pace (``target`` None: not paced)."""
        self.target = target
        self._window_s = RATE_WINDOW_S if target is None else max(
            RATE_WINDOW_S, RATE_WINDOW_PERIODS * period_s / target)
        self.anchor(now, t_ns)

    def anchor(self, now: float, t_ns: int) -> None:
        """A new window from (``now``, ``t_ns``) at the same pace; nothing judged slow yet."""
        self._wall0 = now
        self._t0_ns = t_ns
        self.slow = False

    def sample(self, now: float, t_ns: int) -> tuple[float, bool]:
        """``(factor, slow)``: the factor of the window so far (of the last judged one when
        this one is too short, if there was one) and whether the last judged one was slow."""
        wall = now - self._wall0
        if wall <= 0.0:
            return self.factor, self.slow
        factor = (t_ns - self._t0_ns) / NS_PER_S / wall
        if wall >= self._window_s:
            self.factor = factor
            self.slow = self.target is not None and factor < RATE_WARN_FRACTION * self.target
            self._wall0 = now
            self._t0_ns = t_ns
        elif not self.factor:
            return factor, self.slow
        return self.factor, self.slow


__all__ = ['ALL_PARAMETERS', 'MAX_CATCH_UP_WALL_S', 'MAX_RECENT_STAMPS', 'MAX_STEPS_PER_PUBLISH',
           'MAX_TICK_WALL_S', 'MIN_PACE_PERIOD_S', 'PARAMETERS', 'RATE_WARN_FRACTION',
           'RATE_WINDOW_PERIODS', 'RATE_WINDOW_S', 'RECENT_STAMPS', 'RECENT_WALL_S',
           'CommandRefusedError', 'DynamicsConfig', 'Pacer', 'RateMeter', 'Simulator',
           'recent_stamps']
