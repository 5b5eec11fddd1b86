"""``bag plot``: a PNG of a bag's joint states and end-effector path (:func:`plot_bag`).

Reads through :class:`arm2r.bag.BagReader` and decodes CDR with ``rclpy.serialization`` (imported
when a plot is drawn, like matplotlib), so importing this module needs neither.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

from arm2r.bag.mcap_io import BagError, BagReader, bag_summary, topic_key
from arm2r.bag.plan import check_positive, message_class, not_cdr
from arm2r.stamps import NS_PER_S

JOINT_STATE = 'sensor_msgs/msg/JointState'
POSE_STAMPED = 'geometry_msgs/msg/PoseStamped'
DEFAULT_POSE_TOPIC = '/kinematics/end_effector_pose'


@dataclass
class PlotResult:
    """What :func:`plot_bag` drew."""

    output: str
    joint_topics: list[str]
    joints: list[str]
    joint_messages: int
    path_source: str  # a PoseStamped topic, or 'forward kinematics of <topic>'
    path_points: int
    complete: bool
    error: str | None


def plot_bag(path: str | os.PathLike, output: str | os.PathLike, *,
             joint_topic: str | None = None, pose_topic: str | None = None,
             l1: float = 1.0, l2: float = 0.8, dpi: int = 100) -> PlotResult:
    """Write a PNG: joint positions, velocities, efforts over time, and the end-effector path.

    Joint data comes from every ``sensor_msgs/msg/JointState`` topic (or ``joint_topic``).
    The path is from a ``geometry_msgs/msg/PoseStamped`` topic (``pose_topic``, else
    ``/kinematics/end_effector_pose``, else any), or else forward kinematics of the first two
    joints with link lengths ``l1``, ``l2`` (m), drawn over the reachable annulus
    ``|l1 - l2| <= r <= l1 + l2``. The time axis is the joint states' header stamps (the
    simulation time, which a lockstep run compresses in wall time) relative to the first one,
    or the log time since the bag start when the stamps are zero.
    """
    import matplotlib

    matplotlib.use('Agg')
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Wedge
    from rclpy.serialization import deserialize_message

    from arm2r.kinematics import forward_kinematics
    from arm2r.model import ArmParams
    from arm2r.ros.common import stamp_to_ns

    check_positive('--l1', l1)
    check_positive('--l2', l2)
    summary = bag_summary(path)
    by_type = {}
    refused = {}  # topic -> why it cannot be decoded (not CDR)
    for topic in summary.topics.values():
        if topic.count:
            if not_cdr(topic):
                refused[topic.topic] = f'{topic.topic}: {not_cdr(topic)}'
                continue
            by_type.setdefault(topic.type_name, []).append(topic.topic)

    def pick(name: str, type_name: str) -> str:
        """The recorded name of topic ``name`` (with or without its slash) of ``type_name``."""
        match = [t for t in by_type.get(type_name, []) if topic_key(t) == topic_key(name)]
        if match:
            return match[0]
        why = next((r for t, r in refused.items() if topic_key(t) == topic_key(name)), '')
        raise BagError(f'{path}: ' + (f'cannot plot {why}' if why else
                                      f'no {type_name} messages on {topic_key(name)}'))

    if joint_topic is not None:
        joint_topics = [pick(joint_topic, JOINT_STATE)]
    else:
        joint_topics = by_type.get(JOINT_STATE, [])
    if not joint_topics:
        listed = ', '.join(f'{t.topic} [{t.type_name}]' for t in summary.topics.values())
        raise BagError(f'{path} has no {JOINT_STATE} messages to plot (topics: '
                       f'{listed or "none"})' + ''.join(f'; {r}' for r in refused.values()))
    pose_topics = by_type.get(POSE_STAMPED, [])
    if pose_topic is not None:
        pose_topic = pick(pose_topic, POSE_STAMPED)
    elif DEFAULT_POSE_TOPIC in pose_topics:
        pose_topic = DEFAULT_POSE_TOPIC
    elif pose_topics:
        pose_topic = pose_topics[0]

    joint_cls = message_class(JOINT_STATE)
    pose_cls = message_class(POSE_STAMPED) if pose_topic else None
    t_start = summary.start_ns or 0
    # series[(topic, joint)] = {'t': [], 'position': [], 'velocity': [], 'effort': []}
    series: dict[tuple[str, str], dict[str, list]] = {}
    fk_t, fk_q = [], []
    pose_xy = []
    joint_messages = 0
    stamp_origin: int | None = None  # first joint-state stamp (ns); 0: use log times
    wanted = list(joint_topics) + ([pose_topic] if pose_topic else [])
    reader = BagReader(path)
    for channel, log_time, _, data in reader.messages(wanted):
        t = (log_time - t_start) / NS_PER_S
        if channel.topic == pose_topic:
            pose = deserialize_message(data, pose_cls).pose.position
            pose_xy.append((pose.x, pose.y))
            continue
        message = deserialize_message(data, joint_cls)
        joint_messages += 1
        stamp = stamp_to_ns(message.header.stamp)
        if stamp_origin is None:
            stamp_origin = stamp if stamp > 0 else 0
        if stamp_origin:
            t = (stamp - stamp_origin) / NS_PER_S
        names = list(message.name) or [f'joint{i + 1}' for i in range(len(message.position))]
        for i, name in enumerate(names):
            entry = series.setdefault((channel.topic, name), {
                't': [], 'position': [], 'velocity': [], 'effort': []})
            entry['t'].append(t)
            for key in ('position', 'velocity', 'effort'):
                values = getattr(message, key)
                entry[key].append(values[i] if i < len(values) else math.nan)
        if channel.topic == joint_topics[0] and len(message.position) >= 2:
            fk_t.append(t)
            fk_q.append((message.position[0], message.position[1]))

    figure = Figure(figsize=(13, 8))
    FigureCanvasAgg(figure)
    grid = figure.add_gridspec(3, 2, width_ratios=(1.7, 1.0))
    axes = [figure.add_subplot(grid[0, 0])]
    axes += [figure.add_subplot(grid[i, 0], sharex=axes[0]) for i in (1, 2)]
    labels = {'position': 'position (rad)', 'velocity': 'velocity (rad/s)',
              'effort': 'effort (N m)'}
    multi_topic = len(joint_topics) > 1
    for axis, key in zip(axes, ('position', 'velocity', 'effort'), strict=True):
        drawn = False
        for (topic, joint), entry in series.items():
            values = np.asarray(entry[key], dtype=float)
            if np.isfinite(values).any():
                label = f'{topic} {joint}' if multi_topic else joint
                axis.plot(entry['t'], values, label=label, linewidth=1.2)
                drawn = True
        axis.set_ylabel(labels[key])
        axis.grid(True, alpha=0.3)
        if drawn:
            axis.legend(loc='upper right', fontsize='small')
        else:
            axis.text(0.5, 0.5, f'no {key} data', transform=axis.transAxes, ha='center',
                      va='center', color='gray')
    axes[0].set_title(f'Joint states ({", ".join(joint_topics)})')
    axes[2].set_xlabel('header stamp since the first joint state (s)' if stamp_origin
                       else 'time since bag start (s)')

    workspace = figure.add_subplot(grid[:, 1])
    r_min, r_max = abs(l1 - l2), l1 + l2
    workspace.add_patch(Wedge((0.0, 0.0), r_max, 0.0, 360.0, width=r_max - r_min,
                              facecolor='tab:green', alpha=0.12, edgecolor='none',
                              label=f'reachable {r_min:g} <= r <= {r_max:g} m'))
    for radius in (r_min, r_max):
        if radius > 0:
            workspace.add_patch(Circle((0.0, 0.0), radius, fill=False, edgecolor='tab:green',
                                       linewidth=0.8, linestyle='--'))
    if pose_topic:
        path_source = pose_topic
        xy = np.asarray(pose_xy, dtype=float).reshape(-1, 2)
    else:
        path_source = f'forward kinematics of {joint_topics[0]} (l1={l1:g}, l2={l2:g} m)'
        q = np.asarray(fk_q, dtype=float).reshape(-1, 2)
        # Only the lengths matter to forward kinematics; a foreign bag may hold NaN positions.
        xy = forward_kinematics(ArmParams(l1=l1, l2=l2), q[np.isfinite(q).all(axis=1)])
    if len(xy):
        workspace.plot(xy[:, 0], xy[:, 1], color='tab:blue', linewidth=1.3,
                       label='end-effector path')
        workspace.plot(xy[0, 0], xy[0, 1], 'o', color='tab:blue', label='start')
        workspace.plot(xy[-1, 0], xy[-1, 1], 's', color='tab:red', label='end')
    else:
        workspace.text(0.5, 0.5, 'no end-effector data', transform=workspace.transAxes,
                       ha='center', va='center', color='gray')
    workspace.plot(0.0, 0.0, '+', color='black', markersize=10)
    limit = 1.1 * r_max
    workspace.set_xlim(-limit, limit)
    workspace.set_ylim(-limit, limit)
    workspace.set_aspect('equal')
    workspace.set_xlabel('x (m, base_link)')
    workspace.set_ylabel('y (m, base_link)')
    workspace.set_title(f'End-effector path: {path_source}', fontsize='small')
    workspace.grid(True, alpha=0.3)
    workspace.legend(loc='lower left', fontsize='small')
    title = os.path.basename(str(path))
    if not summary.complete:
        title += ' (INCOMPLETE: readable part only)'
    figure.suptitle(title)
    figure.tight_layout()
    try:
        figure.savefig(output, dpi=dpi, format='png')
    except OSError as exc:
        raise BagError(f'cannot write {output}: {exc.strerror or exc}') from None
    return PlotResult(
        output=str(output), joint_topics=list(joint_topics),
        joints=sorted({joint for _, joint in series}), joint_messages=joint_messages,
        path_source=path_source, path_points=len(xy), complete=summary.complete,
        error=summary.error)


__all__ = ['DEFAULT_POSE_TOPIC', 'JOINT_STATE', 'POSE_STAMPED', 'PlotResult', 'plot_bag']
