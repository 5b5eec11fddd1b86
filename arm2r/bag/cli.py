"""The ``bag`` command: record, play, inspect and plot rosbag2-compatible MCAP bags.

A small stand-in for ``ros2 bag`` (not on PyPI), writing single ``.mcap`` files that rosbag2,
Foxglove and the ``rosbags`` package open (file format: :mod:`arm2r.bag`); FILE may also be a
rosbag2 bag directory (``metadata.yaml`` and its split files, read in order)::

    bag record [-o FILE] [TOPIC ...] [--all] [--max-messages N] [--duration S]
    bag play FILE [--rate R] [--loop] [--topics T ...] [--remap OLD:=NEW ...]
                  [--start-offset S] [--delay S] [--clock [HZ]] [--force]
    bag info FILE
    bag plot FILE [-o out.png] [--joint-topic T] [--pose-topic T] [--l1 M] [--l2 M]

``record`` subscribes with ``raw=True`` and stores the exact wire bytes; log time is the
receive time on the node's clock (wall time, or /clock with ``--use-sim-time``). Ctrl-C or
SIGTERM finishes the file; a SIGKILL loses at most the open chunk (``--flush-interval``).
``play`` publishes the recorded bytes with the recorded spacing and QoS (reliability and
durability of the original publishers, depth 10); it refuses to play onto a topic that
already has a live publisher (a replay next to the live arm would drive it), unless
``--force``; with ``--clock`` a recorded /clock is not played (one /clock, the bag time);
channels whose message encoding is not CDR are skipped. ``--topics`` and the topic options
match a name with or without its leading slash. ``info`` reads and checks every record; for
a truncated or corrupt file it prints what is readable, a warning line, and exits 1.

The parts: :class:`arm2r.bag.record.BagRecorder` and :class:`arm2r.bag.play.BagPlayer` (nodes
taking a Context), :func:`arm2r.bag.plot.plot_bag`, :func:`arm2r.bag.console.format_info`, the
ROS-free rules of both nodes in :mod:`arm2r.bag.plan`, ``bag identify`` in
:mod:`arm2r.bag.identify`. Here: the argument parsing and the subcommands; :func:`main` takes an
argument list and returns the exit code.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from arm2r.bag.console import StopFlag, format_info
from arm2r.bag.mcap_io import DEFAULT_CHUNK_SIZE, DEFAULT_FLUSH_INTERVAL, BagError, bag_summary
from arm2r.bag.play import DISCOVERY_WAIT_S, BagPlayer
from arm2r.bag.plan import EXCLUDED_TOPICS, parse_remaps
from arm2r.bag.plot import DEFAULT_POSE_TOPIC, JOINT_STATE, POSE_STAMPED, plot_bag
from arm2r.bag.record import BagRecorder
from arm2r.ros.common import make_executor


@contextlib.contextmanager
def _ros_session(ros_argv: list[str]):
    """An rclpy context of this command and its stop flag (SIGINT/SIGTERM); yields
    ``(context, stop, nodes)``: the nodes appended to ``nodes`` are destroyed at the end."""
    context = Context()
    rclpy.init(args=ros_argv, context=context, signal_handler_options=SignalHandlerOptions.NO)
    stop = StopFlag().install()
    nodes: list[Node] = []
    try:
        yield context, stop, nodes
    finally:
        try:
            for node in nodes:
                node.destroy_node()
        finally:
            stop.restore()
            rclpy.try_shutdown(context=context)


def _run_record(args, ros_argv: list[str]) -> int:
    with _ros_session(ros_argv) as (context, stop, nodes):
        recorder = BagRecorder(
            args.output or time.strftime('arm2r_%Y_%m_%d-%H_%M_%S.mcap'), args.topics or None,
            context=context, include_all=args.all, max_messages=args.max_messages,
            duration=args.duration, discovery_period=args.discovery_period,
            status_stream=None if args.quiet else sys.stderr, overwrite=args.overwrite,
            chunk_size=args.chunk_size, flush_interval=args.flush_interval,
            compression=args.compression, use_sim_time=args.use_sim_time)
        nodes.append(recorder)
        executor = make_executor(context, args.executor)
        executor.add_node(recorder)
        try:
            while not stop.is_set and not recorder.done and context.ok():
                executor.spin_once(timeout_sec=0.1)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            executor.shutdown(timeout_sec=0.0)
        if recorder.error:
            raise BagError(recorder.error)
        return 0


def _run_play(args, ros_argv: list[str]) -> int:
    remap = parse_remaps(args.remap or [])
    with _ros_session(ros_argv) as (context, stop, nodes):
        player = BagPlayer(
            args.file, context=context, topics=args.topics, remap=remap, rate=args.rate,
            loop=args.loop, start_offset=args.start_offset, delay=args.delay, force=args.force,
            discovery_wait=args.discovery_wait,
            clock_hz=args.clock, message_stream=None if args.quiet else sys.stderr,
            progress_stream=sys.stderr if sys.stderr.isatty() and not args.quiet else None)
        nodes.append(player)
        result = player.play(should_stop=lambda: stop.is_set or not context.ok())
        if not args.quiet:
            what = 'stopped' if result.interrupted else 'done'
            print(f'bag play: {what}: published {result.published} messages in '
                  f'{result.wall_time:.2f} s', file=sys.stderr)
        if not player.summary.complete:
            raise BagError(f'{player.summary.error} (played only the readable part)')
        return 0


def _run_info(args, ros_argv: list[str]) -> int:
    summary = bag_summary(args.file)
    print(format_info(summary))
    sys.stdout.flush()
    if not summary.complete:
        print(f'bag info: warning: {summary.error}; the figures above cover only the '
              f'{summary.message_count} readable messages', file=sys.stderr)
        return 1
    return 0


def _run_plot(args, ros_argv: list[str]) -> int:
    output = args.output or os.path.splitext(args.file.rstrip('/'))[0] + '.png'
    result = plot_bag(args.file, output, joint_topic=args.joint_topic,
                      pose_topic=args.pose_topic, l1=args.l1, l2=args.l2, dpi=args.dpi)
    print(f'bag plot: wrote {result.output}: {result.joint_messages} joint states '
          f'({", ".join(result.joints)}), path from {result.path_source} '
          f'({result.path_points} points)', file=sys.stderr)
    if not result.complete:
        print(f'bag plot: warning: {result.error}; the plot shows only the readable part',
              file=sys.stderr)
        return 1
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='bag', description='Record, play, inspect and plot rosbag2-compatible MCAP bags.')
    commands = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')

    record = commands.add_parser('record', help='record topics into one .mcap file')
    record.add_argument('topics', nargs='*', metavar='TOPIC',
                        help='topics to record (default: every topic in the graph except '
                        f'{", ".join(EXCLUDED_TOPICS)} and hidden ones)')
    record.add_argument('-o', '--output', help='output file (default: arm2r_<date>.mcap)')
    record.add_argument('--all', action='store_true',
                        help='with no TOPIC: also record the excluded and hidden topics')
    record.add_argument('--max-messages', type=int, metavar='N',
                        help='stop after N messages in total')
    record.add_argument('--duration', type=float, metavar='S', help='stop after S seconds')
    record.add_argument('--overwrite', action='store_true', help='replace an existing file')
    record.add_argument('--use-sim-time', action='store_true',
                        help='log times from /clock instead of the wall clock')
    record.add_argument('--discovery-period', type=float, default=1.0, metavar='S',
                        help='re-scan the graph for new topics every S seconds (default 1)')
    record.add_argument('--chunk-size', type=int, default=DEFAULT_CHUNK_SIZE, metavar='BYTES',
                        help=f'close a chunk at this size (default {DEFAULT_CHUNK_SIZE})')
    record.add_argument('--flush-interval', type=float, default=DEFAULT_FLUSH_INTERVAL,
                        metavar='S', help='close and flush a chunk at this age; a crash loses '
                        f'at most this much (default {DEFAULT_FLUSH_INTERVAL:g} s)')
    record.add_argument('--compression', choices=('zstd', 'lz4', 'none'), default='zstd')
    record.add_argument('--executor', choices=('single', 'events'), default='single',
                        help='rclpy executor: single-threaded (default) or the experimental '
                        'EventsExecutor (faster)')
    record.add_argument('-q', '--quiet', action='store_true', help='no status output')
    record.set_defaults(func=_run_record)

    play = commands.add_parser('play', help='publish the messages of a bag')
    play.add_argument('file')
    play.add_argument('-r', '--rate', type=float, default=1.0, help='speed factor (default 1)')
    play.add_argument('-l', '--loop', action='store_true', help='play again and again')
    play.add_argument('--topics', nargs='+', metavar='TOPIC', help='play only these topics')
    play.add_argument('-m', '--remap', nargs='+', metavar='OLD:=NEW', action='extend',
                      help='publish topic OLD as NEW')
    play.add_argument('--start-offset', type=float, default=0.0, metavar='S',
                      help='start S seconds into the bag')
    play.add_argument('-d', '--delay', type=float, default=0.0, metavar='S',
                      help='before the first message, wait up to S seconds until every topic '
                      'has a subscriber')
    play.add_argument('--clock', type=float, nargs='?', const=40.0, metavar='HZ',
                      help='publish /clock with the bag time at HZ (default 40 Hz)')
    play.add_argument('-f', '--force', action='store_true',
                      help='play even onto topics that live nodes already publish (warns)')
    play.add_argument('--discovery-wait', type=float, default=DISCOVERY_WAIT_S, metavar='S',
                      help='discovery time before checking the topics for live publishers '
                           f'(default {DISCOVERY_WAIT_S:g} s)')
    play.add_argument('-q', '--quiet', action='store_true', help='no messages or progress')
    play.set_defaults(func=_run_play)

    info = commands.add_parser('info', help='summarise and check a bag')
    info.add_argument('file')
    info.set_defaults(func=_run_info)

    plot = commands.add_parser('plot', help='plot joint states and the end-effector path')
    plot.add_argument('file')
    plot.add_argument('-o', '--output', help='PNG to write (default: the bag name with .png)')
    plot.add_argument('--joint-topic', help=f'{JOINT_STATE} topic (default: all)')
    plot.add_argument('--pose-topic', help=f'{POSE_STAMPED} topic for the path (default '
                      f'{DEFAULT_POSE_TOPIC} or any; else forward kinematics)')
    plot.add_argument('--l1', type=float, default=1.0, help='link 1 length, m (default 1.0)')
    plot.add_argument('--l2', type=float, default=0.8, help='link 2 length, m (default 0.8)')
    plot.add_argument('--dpi', type=int, default=100)
    plot.set_defaults(func=_run_plot)

    from arm2r.bag.identify import add_parser as add_identify_parser

    add_identify_parser(commands)
    return parser


def split_ros_args(argv: list[str]) -> tuple[list[str], list[str]]:
    """Split ``argv`` into the tool's own arguments and a ``--ros-args ... [--]`` block.

    Only an explicit ``--ros-args`` block goes to rclpy: rclpy's own filter would also take
    ``OLD:=NEW`` words (the deprecated remap syntax), which are ``bag play --remap`` values.
    """
    if '--ros-args' not in argv:
        return list(argv), []
    start = argv.index('--ros-args')
    rest = argv[start:]
    if '--' in rest[1:]:
        end = rest.index('--', 1)
        return argv[:start] + rest[end + 1:], rest[:end + 1]
    return argv[:start], rest


def main(argv: list[str] | None = None) -> int:
    """Run the ``bag`` command with ``argv`` (default ``sys.argv[1:]``); return the exit code.

    Every failure is one ``bag <command>: error: ...`` line on stderr and exit code 1 (2 for a
    command-line mistake); set ARM2R_BAG_DEBUG=1 to get the traceback of an unexpected error.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    own_argv, ros_part = split_ros_args(argv)
    ros_argv = ['bag', *ros_part]
    args = build_parser().parse_args(own_argv)
    try:
        return args.func(args, ros_argv)
    except BagError as exc:
        print(f'bag {args.command}: error: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f'bag {args.command}: interrupted', file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - a clear line, not a traceback, for the user
        if os.environ.get('ARM2R_BAG_DEBUG'):
            raise
        print(f'bag {args.command}: error: {type(exc).__name__}: {exc} '
              '(set ARM2R_BAG_DEBUG=1 for the traceback)', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
