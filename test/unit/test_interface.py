"""dsmc_ros.interface: the plant's status lines as bringup reads them."""
from dsmc_ros import interface
from dsmc_ros.cli import bringup
import pytest


def test_parse_progress_line_of_the_plant() -> None:
    progress = interface.parse_progress_line(
        'dsmc_plant: progress t=1.2345/12.0000 s samples_per_s=3100.5')
    assert progress == interface.Progress(1.2345, 12.0, 3100.5)
    assert progress.fraction == pytest.approx(1.2345 / 12.0)
    assert bringup.format_progress(progress) == 't = 1.23 / 12.00 s (10 %), 3100 samples/s'
    assert interface.parse_progress_line('dsmc_plant: started') is None
    assert interface.parse_progress_line('dsmc_plant: progress t=x/12 s samples_per_s=1') is None


def test_parse_done_line_of_the_plant() -> None:
    assert interface.parse_done_line(
        'dsmc_plant: done exit=0 samples=2000 wall_s=0.812 overruns=0') == \
        interface.PlantDone(0, 2000, 0.812)
    assert interface.parse_done_line('dsmc_plant: progress t=1/2 s samples_per_s=3') is None
