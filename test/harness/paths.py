"""Paths of the source tree the tests use."""
from pathlib import Path

#: The repository root (the directory with setup.py and package.xml).
ROOT = Path(__file__).resolve().parents[2]
#: The params files of the package.
CONFIG = ROOT / 'config'
#: The paper's scenario: sample time 1e-4 s, the payload change at 6 s.
PAPER = CONFIG / 'paper.yaml'
#: The realtime scenario: sample time 1e-3 s, wall-clock paced.
REALTIME = CONFIG / 'realtime.yaml'
#: The robots shipped with the package (URDF), docs/robot-models.md.
ROBOTS = CONFIG / 'robots'
#: The paper's two-link arm, written to equal the closed form of eq. (29).
PAPER_ARM_URDF = ROBOTS / 'paper_arm.urdf'
#: A UR5 from Universal Robots' published parameters.
UR5_URDF = ROBOTS / 'ur5.urdf'
