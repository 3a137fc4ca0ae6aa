"""The recorder's LiveViewer alone (no ROS): which text it takes, and that it never stops a run."""
from __future__ import annotations

from pathlib import Path

from dsmc_ros.bag.viewer import joint_state_cdr
from dsmc_ros.interface import description_sha256, PLANT_NODE
from dsmc_ros.nodes import recorder_viewer
from dsmc_ros.nodes.recorder_viewer import LiveViewer
from dsmc_ros.nodes.robot_description import PlantRecord
from dsmc_ros.params.files import defaults
from dsmc_ros.params.robots import robot_description_text
from harness.mcap_read import read_mcap
import pytest

TEXT = robot_description_text(defaults(PLANT_NODE))


def viewer(path: Path, authenticated: bool, record: PlantRecord | None, logs: list) -> LiveViewer:
    live = LiveViewer(path, authenticated, lambda data: data.decode(), lambda data: record,
                      lambda level, text: logs.append((level, text)))
    if record is not None:
        live.record(b'record')
    return live


def feed(live: LiveViewer, samples: int, names=('joint1', 'joint2'), start: int = 0) -> None:
    for k in range(start, start + samples):  # Ts = 1 ms
        stamp = k * 1_000_000
        live.state(joint_state_cdr(names, stamp, position=[0.01 * k, -0.02 * k]), stamp)


def test_without_a_key_or_record_the_first_text_is_taken_after_the_wait(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    logs: list = []
    live = viewer(tmp_path / 'viewer', False, None, logs)
    live.description(TEXT.encode())
    feed(live, 100)
    live.write_pending()
    assert not (tmp_path / 'viewer').exists()  # a record naming another text may still come
    monkeypatch.setattr(recorder_viewer, 'RECORD_WAIT', 0.0)
    feed(live, 100)  # (the stamps start again: a new schedule, 5 more due states)
    live.close()
    messages, _ = read_mcap(tmp_path / 'viewer')
    assert len(messages['/tf']) == 10 and live.tf_messages == 10
    assert logs[-1][0] == 'info' and 'with 10 /tf and 0 tracking messages' in logs[-1][1]


def test_with_a_key_only_the_text_the_record_names_is_taken(tmp_path: Path) -> None:
    logs: list = []
    record = PlantRecord(description_sha256(TEXT), defaults(PLANT_NODE))
    live = viewer(tmp_path / 'viewer', True, record, logs)
    live.description(TEXT.replace('link1', 'link_x').encode())  # a stranger's
    feed(live, 40)
    live.write_pending()
    assert not (tmp_path / 'viewer').exists()
    live.description(TEXT.encode())
    feed(live, 40, names=('elbow', 'wrist'), start=40)  # not the model's joints: skipped
    live.close()
    messages, _ = read_mcap(tmp_path / 'viewer')
    assert len(messages['/tf']) == 2 and live.skipped == 2
    assert 'link_x' not in messages['/robot_description'][0][1].data


def test_a_viewer_bag_that_cannot_be_made_is_a_warning_not_an_error(tmp_path: Path) -> None:
    logs: list = []
    (tmp_path / 'viewer').mkdir()  # an earlier one
    record = PlantRecord(description_sha256(TEXT), defaults(PLANT_NODE))
    live = viewer(tmp_path / 'viewer', True, record, logs)
    live.description(TEXT.encode())
    feed(live, 40)
    live.flush()
    live.close()
    assert live.failed and logs == [('warning', logs[0][1])] and 'exists' in logs[0][1]
    # and a record that names no text that came: nothing written, one warning at the end
    logs.clear()
    live = viewer(tmp_path / 'other', True, PlantRecord('0' * 64, {}), logs)
    live.description(TEXT.encode())
    feed(live, 40)
    live.close()
    assert not (tmp_path / 'other').exists()
    assert logs == [('warning', logs[0][1])] and 'did not come' in logs[0][1]
