"""`ntv gap diagnose --fit DIR --holdout DIR`: a directory stands for every bag under it."""
import pytest

from ntv_tools.verb_gap import _bags


def test_a_directory_is_every_bag_under_it(tmp_path):
    for bag in ('fleet/car1/run_b', 'fleet/car1/run_a', 'fleet/car2/run_c'):
        (tmp_path / bag).mkdir(parents=True)
        (tmp_path / bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: {}\n')
    (tmp_path / 'fleet/car2/run_c/not_a_bag_inside').mkdir()        # inside a bag: skipped
    (tmp_path / 'fleet/car2/run_c/not_a_bag_inside/x.mcap').write_bytes(b'')
    (tmp_path / 'single.mcap').write_bytes(b'')
    got = _bags([str(tmp_path / 'fleet'), str(tmp_path / 'single.mcap')])
    assert got == [str(tmp_path / p) for p in ('fleet/car1/run_a', 'fleet/car1/run_b',
                                              'fleet/car2/run_c', 'single.mcap')]
    assert _bags([str(tmp_path / 'fleet/car1/run_a')]) == [str(tmp_path / 'fleet/car1/run_a')]
    (tmp_path / 'empty').mkdir()
    with pytest.raises(ValueError, match='no bag under'):
        _bags([str(tmp_path / 'empty')])
    with pytest.raises(ValueError, match='does not exist'):
        _bags([str(tmp_path / 'missing')])
