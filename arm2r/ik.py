"""The IK request policy: one target in, one joint-space answer (or the reason there is none).

This is what the kinematics node does with an ``ik_request`` (docs/NODES.md#kinematics), with
no ROS in it: solve both branches (:func:`arm2r.kinematics.inverse_kinematics`), optionally
clamp an unreachable target onto the workspace boundary, choose the branch, and express each
joint angle as the 2 pi-equivalent nearest the current joint angle inside the joint limits
(:func:`arm2r.kinematics.equivalent_within_limits`), so the controller moves the short way
round and never past a limit. Relative angles (rad), positions in m in ``base_link``.

Example:
    >>> from arm2r.model import ArmParams
    >>> answer = solve_ik_request(ArmParams(l1=1.0, l2=0.8), 1.0, 0.8, 'down', (6.0, 0.0))
    >>> [round(v, 6) for v in answer.q], answer.reason
    ([6.283185, 1.570796], 'ok')
    >>> solve_ik_request(ArmParams(l1=1.0, l2=0.8), 2.5, 0.0, 'nearest', (0.0, 0.0)).reason
    'beyond_reach'
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from arm2r import kinematics as kin
from arm2r.inputs import as_number, as_pair
from arm2r.model import ArmParams

#: Values of the ``branch`` option: elbow up (q2 <= 0), elbow down (q2 >= 0), or the branch
#: nearer the current joint angles (:func:`arm2r.kinematics.select_branch`).
BRANCHES = ('up', 'down', 'nearest')
#: Values of the ``unreachable`` option: answer nothing, or solve for the nearest reachable point.
UNREACHABLE = ('reject', 'clamp')

#: Reason keys of :attr:`IKAnswer.reason` besides ``'ok'``: the :class:`arm2r.kinematics.IKReason`
#: names in lower case (unreachable targets) and ``'joint_limits'`` (no branch inside them).
REASONS = ('beyond_reach', 'inside_inner', 'at_origin', 'non_finite', 'joint_limits')


@dataclass(frozen=True)
class IKAnswer:
    """The answer to one IK request.

    Attributes:
        q: the joint angles ``(q1, q2)`` (rad) to command, or None when there is no answer.
        reason: ``'ok'`` or one of :data:`REASONS`.
        text: ``''`` when solved, else what is wrong, for a person (with numbers).
        clamped_to: the workspace point solved for instead of an unreachable target (the
            ``clamp`` option), else None.
    """

    q: tuple[float, float] | None
    reason: str
    text: str
    clamped_to: tuple[float, float] | None = None


def solve_ik_request(p: ArmParams, x: float, y: float, branch: str, q_current,
                     unreachable: str = 'reject') -> IKAnswer:
    """Joint angles reaching the target ``(x, y)`` (m) from the joint angles ``q_current`` (rad).

    * Unreachable targets (beyond ``l1 + l2``, inside ``|l1 - l2|``, the base of an arm with
      ``l1 != l2``): no answer with ``unreachable='reject'``; with ``'clamp'`` the target is
      moved onto the nearest point of the workspace (:func:`arm2r.kinematics.clamp_to_workspace`)
      and solved there. A non-finite target is never clamped.
    * ``branch``: ``'up'`` or ``'down'`` solve that branch only; ``'nearest'`` tries the branch
      with the smaller largest joint move within the joint limits first (ties: up), then the
      other one.
    * The base of an arm with ``l1 = l2`` is reached folded with any q1: ``'nearest'`` keeps the
      current q1 (no move of joint 1), ``'up'``/``'down'`` use q1 = 0 (as
      :func:`arm2r.kinematics.inverse_kinematics`); q2 = -pi (up) or +pi (down), one pose: where
      the limits hold both, the one nearer the current q2 (as every angle, below).
    * Each joint angle is the 2 pi-equivalent nearest ``q_current`` inside its limits
      (``p.q1_min .. p.q1_max``, ``p.q2_min .. p.q2_max``); a branch with a joint that has none
      is not an answer (reason ``'joint_limits'`` when no branch is left).

    Raises ValueError (naming the argument) for non-numbers, a bad ``branch`` or ``unreachable``
    value, or a non-finite ``q_current``; a NaN/inf target is an answer with reason
    ``'non_finite'``.
    """
    if branch not in BRANCHES:
        raise ValueError(f'branch must be one of {BRANCHES} (got {branch!r})')
    if unreachable not in UNREACHABLE:
        raise ValueError(f'unreachable must be one of {UNREACHABLE} (got {unreachable!r})')
    x = as_number('x', x, finite=False) if not (isinstance(x, float) and x != x) else x
    y = as_number('y', y, finite=False) if not (isinstance(y, float) and y != y) else y
    q_now = as_pair('q_current', q_current)
    if q_now is None:
        raise ValueError('q_current must be one pair of joint angles (q1, q2)')
    solution = kin.inverse_kinematics(p, x, y)
    clamped = None
    if not solution.reachable and unreachable == 'clamp' and \
            solution.reason is not kin.IKReason.NON_FINITE:
        clamped = kin.clamp_to_workspace(p, x, y)
        solution = kin.inverse_kinematics(p, *clamped)
    if not solution.reachable:
        return IKAnswer(None, solution.reason.name.lower(), solution.message, clamped)
    up = tuple(solution.elbow_up.tolist())
    down = tuple(solution.elbow_down.tolist())
    if branch == 'nearest':
        up_first = kin.select_branch(solution, 'nearest', q_now, p=p).tolist() == list(up)
        tx, ty = clamped if clamped is not None else (x, y)
        if tx == 0.0 and ty == 0.0:  # folded at the base: q1 is free, so it stays
            up = (q_now[0], up[1])
            down = (q_now[0], down[1])
        candidates = [up, down] if up_first else [down, up]
    else:
        candidates = [up if branch == 'up' else down]
    limits = ((p.q1_min, p.q1_max), (p.q2_min, p.q2_max))
    for angles in candidates:
        q = tuple(kin.equivalent_within_limits(angles[i], q_now[i], *limits[i]) for i in (0, 1))
        if not (math.isnan(q[0]) or math.isnan(q[1])):
            return IKAnswer((q[0], q[1]), 'ok', '', clamped)
    return IKAnswer(None, 'joint_limits', (
        f'no {branch} solution inside the joint limits q1 in [{p.q1_min:.4f}, {p.q1_max:.4f}], '
        f'q2 in [{p.q2_min:.4f}, {p.q2_max:.4f}] (branches {candidates})'), clamped)


__all__ = ['BRANCHES', 'IKAnswer', 'REASONS', 'UNREACHABLE', 'solve_ik_request']
