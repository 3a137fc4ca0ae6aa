"""The command delay model (dsmc_ros.core.delay): u(k) = tau(k - d), held on a miss."""
from dsmc_ros.core.delay import (
    Applied, CommandPipeline, DelayModel, miss_draws, MissSchedule)
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest


def test_ideal_model_applies_each_answer_to_its_own_sample():
    pipeline = CommandPipeline(DelayModel())
    for sample in range(5):
        assert pipeline.offer(sample, (float(sample), -float(sample)))
        assert pipeline.apply(sample) == ((float(sample), -float(sample)), Applied.ANSWER)
    assert pipeline.missing_answers == pipeline.injected_misses == 0


def test_delay_applies_the_answer_to_state_k_minus_d_and_zero_before():
    pipeline = CommandPipeline(DelayModel(delay=2))
    applied = []
    for sample in range(6):
        pipeline.offer(sample, (10.0 + sample,))
        applied.append(pipeline.apply(sample))
    assert applied[:2] == [((0.0, 0.0), Applied.STARTUP)] * 2
    assert [torque for torque, _ in applied[2:]] == [(10.0,), (11.0,), (12.0,), (13.0,)]


def test_a_missing_answer_holds_the_previous_torque_and_a_late_one_is_refused():
    pipeline = CommandPipeline(DelayModel())
    pipeline.offer(0, (1.0, 2.0))
    pipeline.apply(0)
    assert pipeline.apply(1) == ((1.0, 2.0), Applied.HOLD_MISSED)
    assert pipeline.missing_answers == 1
    assert not pipeline.offer(1, (5.0, 5.0))  # its sample has been applied: too late
    assert pipeline.offer(2, (3.0, 4.0))
    assert pipeline.apply(2) == ((3.0, 4.0), Applied.ANSWER)


def test_the_first_answer_to_a_state_counts():
    pipeline = CommandPipeline(DelayModel())
    pipeline.offer(0, (1.0,))
    pipeline.offer(0, (9.0,))
    assert pipeline.apply(0) == ((1.0,), Applied.ANSWER)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32), probability=st.floats(0.0, 1.0),
       block=st.integers(1, 5000), count=st.integers(0, 12_000))
def test_miss_draws_are_one_stream_whatever_the_block_size(seed, probability, block, count):
    model = DelayModel(miss_probability=probability, seed=seed)
    schedule = MissSchedule(model, block=block)
    one_by_one = np.array([schedule.missed(k) for k in range(count)], dtype=bool)
    assert np.array_equal(one_by_one, miss_draws(model, count))


def test_miss_probability_gives_that_share_of_held_samples():
    model = DelayModel(miss_probability=0.25, seed=7)
    pipeline = CommandPipeline(model)
    sources = []
    for sample in range(20_000):
        pipeline.offer(sample, (float(sample),))
        sources.append(pipeline.apply(sample)[1])
    held = sources.count(Applied.HOLD_INJECTED)
    assert held == pipeline.injected_misses == int(miss_draws(model, 20_000).sum())
    assert 0.23 < held / 20_000 < 0.27


@pytest.mark.parametrize('changes', [
    {'delay': -1}, {'delay': 1001}, {'delay': 1.0}, {'delay': True},
    {'miss_probability': -0.1}, {'miss_probability': 1.5}, {'miss_probability': float('nan')},
    {'seed': -1}, {'seed': 1.5}])
def test_invalid_delay_models_raise(changes):
    with pytest.raises(ValueError):
        DelayModel(**changes)


def test_asking_for_an_earlier_sample_is_an_error():
    schedule = MissSchedule(DelayModel(miss_probability=0.5), block=4)
    schedule.missed(10)
    with pytest.raises(ValueError):
        schedule.missed(3)
