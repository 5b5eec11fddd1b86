"""The ``bag`` command line (arm2r.bag.cli): info, plot, one-line errors and exit codes, the
``--ros-args`` split.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from bag_helpers import (
    ROSBAG2_DATA,
    cdr,
    joint_bag,
    joint_state,
    run_tool,
    wbag_by_topic,
)

from arm2r.bag import BagWriter, bag_summary


def test_info_prints_the_summary(tmp_path, capsys):
    from arm2r.bag.cli import main

    bag = tmp_path / 'info.mcap'
    joint_bag(bag, 21, 50_000_000)
    assert main(['info', str(bag)]) == 0
    out = capsys.readouterr().out
    assert re.search(r'^Messages:\s+24$', out, re.MULTILINE)
    assert re.search(r'^Duration:\s+1\.000000000s$', out, re.MULTILINE)
    assert re.search(r'Topic: /joint_states +\| Type: sensor_msgs/msg/JointState +\| '
                     r'Count: 21 \| Frequency: 20\.00 Hz', out)
    assert 'Topic: /chatter' in out and 'Count: 3 ' in out
    assert re.search(r'^Start: .*\(5\.000000000\)$', out, re.MULTILINE)


def test_info_on_truncated_and_missing_files_warns_in_one_line_and_exits_1(tmp_path):
    bag = tmp_path / 'whole.mcap'
    joint_bag(bag, 400, 1_000_000, chunk_size=4000)
    data = bag.read_bytes()
    half = tmp_path / 'half.mcap'
    half.write_bytes(data[:len(data) // 2])

    result = run_tool('info', str(half))
    assert result.returncode == 1
    assert 'Traceback' not in result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith('bag info: warning: ') and 'truncated' in line
    count = int(re.search(r'^Messages:\s+(\d+)$', result.stdout, re.MULTILINE).group(1))
    assert 0 < count < 400 + 40

    missing = run_tool('info', str(tmp_path / 'missing.mcap'))
    assert missing.returncode == 1 and missing.stdout == ''
    assert missing.stderr.strip() == f'bag info: error: {tmp_path / "missing.mcap"}: no such file'


def test_bad_input_gives_one_clear_line_and_exit_1(tmp_path, capsys):
    from arm2r.bag.cli import main

    bag = tmp_path / 'ok.mcap'
    joint_bag(bag, 30, 10_000_000)
    data = bytearray(bag.read_bytes())
    data[len(data) // 2] ^= 0x04
    flipped = tmp_path / 'flipped.mcap'
    flipped.write_bytes(bytes(data))
    text = tmp_path / 'notes.mcap'
    text.write_text('not a bag\n')
    only_chatter = tmp_path / 'chatter.mcap'
    with BagWriter(only_chatter) as writer:
        writer.add_channel('/chatter', 'std_msgs/msg/String')
        writer.write('/chatter', cdr(__import__('std_msgs.msg').msg.String(data='x')), 1)

    cases = [
        (['info', str(flipped)], 'warning: .*corrupt'),
        (['info', str(text)], 'error: .*not an MCAP file'),
        (['play', str(bag), '--topics', '/nope'], 'error: no topic of .* matches'),
        (['play', str(bag), '--remap', 'nonsense'], "error: bad --remap rule 'nonsense'"),
        (['play', str(bag), '--rate', '0'], 'error: --rate must be'),
        (['play', str(tmp_path / 'missing.mcap')], 'error: .*no such file'),
        (['plot', str(only_chatter), '-o', str(tmp_path / 'x.png')],
         'error: .*no sensor_msgs/msg/JointState messages'),
        (['plot', str(bag), '-o', str(tmp_path / 'no' / 'dir' / 'x.png')],
         'error: cannot write'),
        (['record', '-o', str(bag)], 'error: .*already exists'),
    ]
    for argv, pattern in cases:
        assert main(argv) == 1, argv
        captured = capsys.readouterr()
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1, (argv, captured.err)
        assert re.search(pattern, lines[0]), (argv, lines[0])
        assert lines[0].startswith(f'bag {argv[0]}: ')
    assert bag_summary(bag).complete  # the refused record did not touch the existing bag


def test_plot_writes_a_png_with_the_forward_kinematics_or_the_pose_path(tmp_path):
    from arm2r.bag.plot import plot_bag

    bag = tmp_path / 'fk.mcap'
    joint_bag(bag, 50, 20_000_000)
    png = tmp_path / 'fk.png'
    result = plot_bag(bag, png, l1=1.0, l2=0.8)
    content = png.read_bytes()
    assert content.startswith(b'\x89PNG\r\n\x1a\n') and len(content) > 20_000
    assert result.path_source.startswith('forward kinematics of /joint_states')
    assert (result.joint_messages, result.path_points) == (50, 50)
    assert result.joints == ['joint1', 'joint2'] and result.complete

    with_pose = tmp_path / 'pose.mcap'
    joint_bag(with_pose, 20, 20_000_000, pose_topic='/kinematics/end_effector_pose')
    result = plot_bag(with_pose, tmp_path / 'pose.png')
    assert result.path_source == '/kinematics/end_effector_pose' and result.path_points == 20
    assert (tmp_path / 'pose.png').stat().st_size > 20_000

    # A foreign bag with a non-finite position: plotted, the point left out of the FK path.
    holed = tmp_path / 'nan.mcap'
    with BagWriter(holed) as writer:
        writer.add_channel('/joint_states', 'sensor_msgs/msg/JointState')
        for i in range(5):
            message = joint_state(i)
            if i == 2:
                message.position = [math.nan, 0.0]
            writer.write('/joint_states', cdr(message), 5_000_000_000 + i * 20_000_000)
    result = plot_bag(holed, tmp_path / 'nan.png')
    assert (result.joint_messages, result.path_points) == (5, 4)


def test_ros_arguments_are_split_from_the_tool_arguments():
    from arm2r.bag.cli import split_ros_args

    assert split_ros_args(['play', 'x.mcap', '--remap', 'a:=b']) == (
        ['play', 'x.mcap', '--remap', 'a:=b'], [])
    assert split_ros_args(['record', '--ros-args', '-p', 'use_sim_time:=true']) == (
        ['record'], ['--ros-args', '-p', 'use_sim_time:=true'])
    assert split_ros_args(['record', '--ros-args', '-r', '__ns:=/x', '--', '/a']) == (
        ['record', '/a'], ['--ros-args', '-r', '__ns:=/x', '--'])


def test_info_on_a_split_rosbag2_bag_lists_its_files_and_counts_every_message():
    result = run_tool('info', str(ROSBAG2_DATA / 'wbag'))
    assert result.returncode == 0, result.stderr
    files = re.findall(r'(\S+wbag_\d\.mcap)$', result.stdout, re.MULTILINE)
    assert [Path(f).name for f in files] == [f'wbag_{i}.mcap' for i in range(5)]
    assert re.search(r'^Messages:\s+6074$', result.stdout, re.MULTILINE)
    counts = dict(re.findall(r'Topic: (\S+)\s+\|.*?\| Count: (\d+) \|', result.stdout))
    assert {t: int(c) for t, c in counts.items()} == {
        t: len(m) for t, m in wbag_by_topic().items()}
