"""The plant's robot in a recorded run: which URDF it ran, checked against its signed record.

A plant publishes the URDF text of its robot on `robot_description` (std_msgs/String, which
cannot carry a tag) and puts the text's SHA-256 into its initial parameter record
(`robot_description_sha256`), which it signs with the run key. So the analysis takes the
plant's URDF (`plant_urdf`) from the bag's robot_description messages whose SHA-256 is the
record's, else from the record's own `robot_description` value or the params file's
robot_description(_file) when those match it:

- with the run's key (the record is signed) only a text whose SHA-256 is the record's is used;
  the other texts on the topic are counted as ignored (not the run's plant). A record without
  a SHA-256 (a plant of an older version) authenticates no text: the replay is not done.
- without a key the text whose SHA-256 is the record's is used, the others counted as
  conflicts; without a SHA-256 in the bag the first text is used.

`dsmc_ros.params.robots.plant_model` builds the model with the plant's locked joints and g
(its parameter values).
The closed form (no robot_description(_file) in the plant's values) needs none of this: its
replay is eq. (29) from m1, m2, l1, l2, g (dsmc_ros.analysis.loop).
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Final

from ..interface import (
    description_sha256, PLANT_NODE, ROBOT_DESCRIPTION, ROBOT_DESCRIPTION_SHA256)
from ..params import ConfigError
from ..params.robots import robot_source

ROBOT_DESCRIPTION_TOPIC: Final = ROBOT_DESCRIPTION.absolute
"""Where a bag holds the plant's URDF text ('/robot_description')."""


def recorded_sha256(run: Any) -> str | None:
    """Return the robot_description_sha256 of the plant's initial record (None: none)."""
    for _, source, values in run.parameter_records.get(PLANT_NODE, ()):
        if source == 'initial' and isinstance(values.get(ROBOT_DESCRIPTION_SHA256), str):
            return values[ROBOT_DESCRIPTION_SHA256]
    return None


def plant_urdf(run: Any, plant: Mapping[str, Any], topic: str = ROBOT_DESCRIPTION_TOPIC
               ) -> str | None:
    """Return the URDF text the run's plant ran (module docstring), or None if none is known.

    Texts that are not the record's are counted in `run.provenance` (ignored with a key,
    conflicts without).
    """
    texts = list(run.robot_descriptions)
    sha256 = recorded_sha256(run)
    provenance = run.provenance
    if sha256 is None:
        if provenance.authenticated:
            provenance.ignore(topic, len(texts), "the run's plant (its signed record has no "
                              'robot_description_sha256 to check them against)')
            return None
        if texts:
            return texts[0]
        return _local_text(plant)
    wrong = [text for text in texts if description_sha256(text) != sha256]
    if provenance.authenticated:
        provenance.ignore(topic, len(wrong), "the run's plant (its signed "
                          'robot_description_sha256)')
    else:
        for text in wrong[:3]:
            provenance.conflict(topic, f'a text with SHA-256 {description_sha256(text)[:16]}..., '
                                f"the plant's record says {sha256[:16]}...")
        for _ in wrong[3:]:
            provenance.conflict(topic, 'another text')
    for text in texts:
        if description_sha256(text) == sha256:
            return text
    local = _local_text(plant)
    return local if local is not None and description_sha256(local) == sha256 else None


def run_urdf(run: Any, plant: Mapping[str, Any], topic: str = ROBOT_DESCRIPTION_TOPIC
             ) -> str | None:
    """Return `plant_urdf` of the run, chosen once (the replay and the visuals ask for it)."""
    if run.plant_urdf is False:
        run.plant_urdf = plant_urdf(run, plant, topic)
    return run.plant_urdf


def _local_text(plant: Mapping[str, Any]) -> str | None:
    """Return the URDF of the plant's values (the record's text, the params file's file)."""
    try:
        source = robot_source(plant)
    except ConfigError:
        return None
    return None if source is None else source.text
