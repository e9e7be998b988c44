"""The shared options (--remap, --map, --tilt-joint, --vehicle): parsing, precedence and
one-line errors naming the topic or key."""
import argparse

import pytest

from ntv_ingest import options, topics
from ntv_ingest.errors import OptionsError, TopicError
from ntv_ingest.samples import choose_joint


def test_remap_pairs_are_read_as_ros2_bag_play_reads_them():
    assert options.parse_remap('/imu/front:=/ntv/imu/chassis') == ('/imu/front', topics.CHASSIS)
    assert options.parse_remap('imu/rear:=ntv/imu/body') == ('/imu/rear', topics.BODY)


@pytest.mark.parametrize('text, message', [
    ('/imu/front', 'expected FROM:=TO'),
    (':=/ntv/imu/body', 'expected FROM:=TO'),
    ('/imu/front:=/ntv/imu/front', '/ntv/imu/front is not a topic the verbs read'),
])
def test_bad_remap_is_one_line_naming_it(text, message):
    with pytest.raises(OptionsError, match=message):
        options.parse_remap(text)


def test_map_file_and_command_line(tmp_path):
    f = tmp_path / 'map.yaml'
    f.write_text('remap:\n'
                 '  /imu/front: /ntv/imu/chassis\n'
                 '  /imu/rear: /ntv/imu/body\n'
                 '  /joint_states: [/ntv/tilt/potentiometer, /ntv/steering]\n')
    opt = options.make_options(['/imu/a:=/ntv/imu/chassis'], f)
    assert opt.source(topics.CHASSIS) == '/imu/a'             # the command line wins
    assert opt.source(topics.BODY) == '/imu/rear'
    assert opt.source(topics.POT) == opt.source(topics.STEERING) == '/joint_states'
    assert opt.source(topics.ODOM) == topics.ODOM


@pytest.mark.parametrize('text, message', [
    ('remap: [a, b]\n', 'expected a mapping with key remap'),
    ('remap: {/a: /ntv/imu/chassis}\ntilt: x\n', "unknown key 'tilt'"),
    ('remap: {/a: /ntv/imu/chasis}\n', 'remap key /a: /ntv/imu/chasis is not a topic'),
    ('remap: {/a: 3}\n', 'remap key .*/a.*: topic names must be strings'),
    ('remap: {/a: /ntv/imu/chassis, /b: /ntv/imu/chassis}\n',
     'two bag topics remapped to /ntv/imu/chassis: /a and /b'),
    ('remap: {/a: [unclosed\n', 'not YAML'),
])
def test_bad_map_file_is_one_line_naming_the_key(tmp_path, text, message):
    f = tmp_path / 'map.yaml'
    f.write_text(text)
    with pytest.raises(OptionsError, match=message):
        options.make_options([], f)


def test_missing_map_file(tmp_path):
    with pytest.raises(OptionsError, match='--map .*nope.yaml: No such file'):
        options.make_options([], tmp_path / 'nope.yaml')


@pytest.mark.parametrize('rate, ok', [(100.0, True), (50.0, True), (250.0, True),
                                      (76.0, False), (2000.0, False), (0.0, False)])
def test_grid_rate_is_a_whole_number_of_model_steps(rate, ok):
    if ok:
        assert options.IngestOptions(grid_rate_hz=rate).grid_period_ns % 1_000_000 == 0
    else:
        with pytest.raises(OptionsError, match='whole number of 1 ms model steps'):
            options.IngestOptions(grid_rate_hz=rate)


def test_every_verb_gets_the_same_arguments(tmp_path):
    vehicle = tmp_path / 'v.yaml'
    vehicle.write_text('{}\n')
    p = argparse.ArgumentParser()
    options.add_arguments(p)
    args = p.parse_args(['--remap', '/f:=/ntv/imu/chassis', '--remap', '/r:=/ntv/imu/body',
                         '--tilt-joint', 'pot', '--vehicle', str(vehicle)])
    opt = options.from_args(args)
    assert (opt.source(topics.CHASSIS), opt.source(topics.BODY)) == ('/f', '/r')
    assert opt.joint(topics.POT) == 'pot' and opt.joint(topics.STEERING) is None
    assert opt.vehicle == vehicle


class _Js:
    def __init__(self, names):
        self.name = names
        self.position = [0.0] * len(names)


@pytest.mark.parametrize('names, asked, expect', [
    (['tilt_joint'], None, 'tilt_joint'),
    (['pot'], None, 'pot'),                                  # the only joint
    (['wheel', 'tilt_joint', 'steer'], None, 'tilt_joint'),  # the default name
    (['wheel', 'pot'], 'pot', 'pot'),
    ([], None, None),                                        # no names, one position
])
def test_tilt_joint_choice(names, asked, expect):
    msgs = [(0, _Js(names))]
    assert choose_joint(topics.POT, '/js', msgs, asked) == expect


@pytest.mark.parametrize('names, asked, message', [
    (['wheel', 'pot'], None, '/js .read as /ntv/tilt/potentiometer. holds joints pot, wheel: '
                             'name the one to read with --tilt-joint NAME'),
    (['wheel', 'pot'], 'tilt', "no joint 'tilt' in its messages .joints: pot, wheel."),
])
def test_tilt_joint_errors_name_the_joints(names, asked, message):
    with pytest.raises(TopicError, match=message):
        choose_joint(topics.POT, '/js', [(0, _Js(names))], asked)
