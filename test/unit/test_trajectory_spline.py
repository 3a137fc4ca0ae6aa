"""JTC's interpolation (dsmc_ros.core.trajectory_spline): values, continuity, two paths."""
from dsmc_ros.core.trajectory_points import (
    JointTrajectory, TrajectoryError, TrajectoryPoint, TrajectoryRules, validate_trajectory)
from dsmc_ros.core.trajectory_spline import (
    build_reference, HoldReference, ReferenceState, SplineReference, StepReference)
from hypothesis import assume, given, settings, strategies as st
import numpy as np
import pytest

RULES = TrajectoryRules(('a', 'b'), allow_nonzero_velocity_at_trajectory_end=True)
REST = ReferenceState((0.0, 0.0), (0.0, 0.0), (0.0, 0.0))


def reference(points, start=REST, activation=0.0, interpolation='splines', start_time=0.0):
    valid = validate_trajectory(JointTrajectory(('a', 'b'), points, start_time), RULES)
    return build_reference(valid, start, activation, interpolation)[0]


def at(piece, time):
    return tuple(np.array(values) for values in piece.sample(time))


def test_positions_only_interpolate_linearly():
    piece = reference([TrajectoryPoint(0.0, (0.0, 1.0)), TrajectoryPoint(1.0, (2.0, 0.0))])
    position, velocity, acceleration = at(piece, 0.25)
    assert position.tolist() == [0.5, 0.75]
    assert velocity.tolist() == [2.0, -1.0] and acceleration.tolist() == [0.0, 0.0]


def test_positions_and_velocities_interpolate_cubically():
    # p(tau) = 3 tau^2 - 2 tau^3 from (0, 0) to (1, 0) in 1 s
    piece = reference([TrajectoryPoint(0.0, (0.0, 0.0), (0.0, 0.0)),
                       TrajectoryPoint(1.0, (1.0, 0.0), (0.0, 0.0))])
    for tau in (0.25, 0.5, 0.75):
        position, velocity, acceleration = at(piece, tau)
        assert position[0] == pytest.approx(3 * tau**2 - 2 * tau**3, abs=1e-15)
        assert velocity[0] == pytest.approx(6 * tau - 6 * tau**2, abs=1e-15)
        assert acceleration[0] == pytest.approx(6 - 12 * tau, abs=1e-14)


def test_positions_velocities_and_accelerations_interpolate_quintically():
    # p(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5, rest to rest in 1 s
    piece = reference([TrajectoryPoint(0.0, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
                       TrajectoryPoint(1.0, (1.0, 0.0), (0.0, 0.0), (0.0, 0.0))])
    position, velocity, acceleration = at(piece, 0.25)
    assert position[0] == pytest.approx(0.103515625, abs=1e-15)
    assert velocity[0] == pytest.approx(30 / 16 - 60 / 64 + 30 / 256, abs=1e-15)
    assert acceleration[0] == pytest.approx(15 - 180 / 16 + 120 / 64, abs=1e-14)
    assert at(piece, 0.5)[0][0] == pytest.approx(0.5, abs=1e-15)


def test_the_lead_segment_starts_at_the_current_state_and_takes_the_first_points_degree():
    start = ReferenceState((0.5, -0.5), (0.2, 0.1), (0.3, -0.4))
    for fields, continuous in (({}, 1), ({'velocities': (0.0, 0.0)}, 2),
                               ({'velocities': (0.0, 0.0), 'accelerations': (0.0, 0.0)}, 3)):
        piece = reference([TrajectoryPoint(2.0, (1.0, 1.0), **fields)], start, activation=4.0)
        assert piece.knots.tolist() == [4.0] and piece.end_time == 6.0
        state = at(piece, 4.0)
        assert state[0].tolist() == [0.5, -0.5]  # exactly the state it replaces
        expected = (start.velocity, start.acceleration)
        for derivative in range(1, 3):
            equal = state[derivative].tolist() == list(expected[derivative - 1])
            assert equal == (derivative < continuous), (fields, derivative)


def test_after_the_last_point_it_is_held_as_given():
    piece = reference([TrajectoryPoint(1.0, (1.0, 2.0), (0.5, 0.0))], activation=0.0)
    for time in (1.0, 1.5, 1e6):
        assert [v.tolist() for v in at(piece, time)] == [[1.0, 2.0], [0.5, 0.0], [0.0, 0.0]]


def test_points_before_the_activation_time_are_dropped_and_the_last_always_stays():
    points = [TrajectoryPoint(t, (t, -t)) for t in (1.0, 2.0, 3.0)]
    valid = validate_trajectory(JointTrajectory(('a', 'b'), points, start_time=10.0), RULES)
    piece, dropped = build_reference(valid, REST, 11.5)
    assert dropped == 1 and piece.knots.tolist() == [11.5, 12.0]
    assert at(piece, 11.5)[0].tolist() == [0.0, 0.0]  # from the current state, not point 1
    assert at(piece, 12.0)[0].tolist() == [2.0, -2.0]
    piece, dropped = build_reference(valid, REST, 20.0)
    assert dropped == 2 and len(piece.knots) == 0
    assert at(piece, 20.0)[0].tolist() == [3.0, -3.0]


def test_interpolation_none_gives_the_start_state_then_the_next_point():
    start = ReferenceState((0.5, 0.5), (0.0, 0.0), (0.0, 0.0))
    piece = reference([TrajectoryPoint(t, (t, 2 * t)) for t in (1.0, 2.0, 3.0)], start,
                      interpolation='none')
    assert isinstance(piece, StepReference)
    samples = {time: at(piece, time)[0].tolist() for time in (0.0, 0.99, 1.0, 1.5, 2.0, 3.0, 9.0)}
    assert samples == {0.0: [0.5, 0.5], 0.99: [0.5, 0.5], 1.0: [2.0, 4.0], 1.5: [2.0, 4.0],
                       2.0: [3.0, 6.0], 3.0: [3.0, 6.0], 9.0: [3.0, 6.0]}


def test_a_hold_is_constant_with_zero_rates():
    hold = HoldReference((1.0, 2.0))
    assert hold.sample(5.0) == ([1.0, 2.0], [0.0, 0.0], [0.0, 0.0])
    position, velocity, _ = hold.evaluate(np.arange(4.0))
    assert position.tolist() == [[1.0, 2.0]] * 4 and not velocity.any()
    with pytest.raises(ValueError, match='finite'):
        HoldReference((np.nan, 0.0))


def kinds():
    return st.sampled_from(('positions', 'velocities', 'accelerations'))


@st.composite
def trajectories(draw, min_points=1, max_points=12):
    count = draw(st.integers(min_points, max_points))
    kind = draw(kinds())
    gaps = draw(st.lists(st.floats(0.01, 2.0), min_size=count, max_size=count))
    times = np.cumsum(gaps)
    # no subnormals: a0 / 2 of one underflows, the one place a knot is not exact
    values = st.lists(st.floats(-2.0, 2.0, allow_subnormal=False), min_size=2, max_size=2)
    points = []
    for time in times:
        fields = {'positions': draw(values)}
        if kind != 'positions':
            fields['velocities'] = draw(values)
        if kind == 'accelerations':
            fields['accelerations'] = draw(values)
        points.append(TrajectoryPoint(float(time), **fields))
    return points, kind


def horner(coefficients, tau):
    """Position, velocity, acceleration of one segment at tau, in plain float arithmetic."""
    c = coefficients
    position = sum(c[i] * tau**i for i in range(6))
    velocity = sum(i * c[i] * tau**(i - 1) for i in range(1, 6))
    acceleration = sum(i * (i - 1) * c[i] * tau**(i - 2) for i in range(2, 6))
    return position, velocity, acceleration


@settings(max_examples=80, deadline=None)
@given(drawn=trajectories(min_points=2))
def test_knots_are_exact_and_the_spline_is_continuous_as_its_degree_says(drawn):
    points, kind = drawn
    valid = validate_trajectory(JointTrajectory(('a', 'b'), points, start_time=10.0), RULES)
    piece, _ = build_reference(valid, REST, 10.0 + points[0].time_from_start)  # no lead
    assert piece.knots[0] == 10.0 + points[0].time_from_start
    assert isinstance(piece, SplineReference)
    continuous = {'positions': 1, 'velocities': 2, 'accelerations': 3}[kind]
    for index, point in enumerate(points[1:], 1):
        knot = piece.knots[index] if index < len(piece.knots) else piece.end_time
        state = piece.sample(float(knot))
        assert state[0] == list(point.positions)  # exact at every knot
        if kind != 'positions':
            assert state[1] == list(point.velocities)
        if kind == 'accelerations':
            assert state[2] == list(point.accelerations)
        duration = knot - piece.knots[index - 1]
        for joint in range(2):
            before = horner(piece.coefficients[index - 1, :, joint], duration)
            scale = 1.0 + max(abs(v) for v in before) + 1.0 / duration**2
            for derivative in range(continuous):
                assert before[derivative] == pytest.approx(state[derivative][joint],
                                                           abs=1e-9 * scale), derivative


@settings(max_examples=60, deadline=None)
@given(drawn=trajectories(), interpolation=st.sampled_from(('splines', 'none')),
       activation=st.floats(-1.0, 5.0), seed=st.integers(0, 2**32 - 1))
def test_scalar_and_vector_sampling_agree_bit_for_bit(drawn, interpolation, activation, seed):
    points, _ = drawn
    start = ReferenceState((0.3, -0.2), (0.1, 0.4), (-0.5, 0.25))
    piece = reference(points, start, activation, interpolation, start_time=0.5)
    rng = np.random.default_rng(seed)
    end = piece.end_time
    times = np.concatenate((rng.uniform(activation, max(activation, end) + 1.0, 3000),
                            [activation, end],
                            np.asarray(getattr(piece, 'knots', []))))
    vector = piece.evaluate(times)
    scalar = [piece.sample(float(time)) for time in times]
    for derivative in range(3):
        assert np.array_equal(vector[derivative], np.array([s[derivative] for s in scalar]))


@settings(max_examples=30, deadline=None)
@given(drawn=trajectories(min_points=2))
def test_a_sampled_spline_stays_finite_between_knots(drawn):
    points, _ = drawn
    assume(len(points) >= 2)
    piece = reference(points, activation=0.0)
    times = np.linspace(0.0, piece.end_time + 0.5, 500)
    assert all(np.isfinite(values).all() for values in piece.evaluate(times))


def test_unknown_interpolation_and_unfilled_joints_are_refused():
    valid = validate_trajectory(JointTrajectory(('a', 'b'), [TrajectoryPoint(1.0, (0, 0))]),
                                RULES)
    with pytest.raises(ValueError, match='interpolation'):
        build_reference(valid, REST, 0.0, 'cubic')
    partial = validate_trajectory(
        JointTrajectory(('a',), [TrajectoryPoint(1.0, (0.0,))]),
        TrajectoryRules(('a', 'b'), allow_partial_joints_goal=True))
    with pytest.raises(ValueError, match='fill_held_joints'):
        build_reference(partial, REST, 0.0)


def test_a_segment_too_short_for_its_values_is_refused_and_a_point_within_1_ns_is_reached():
    # 1e-70 s apart, the points fall on one time once 5 s is added: no polynomial fits
    with pytest.raises(TrajectoryError, match='too short') as caught:
        reference([TrajectoryPoint(1e-70, (1.0, 0.0), (1.0, 0.0)),
                   TrajectoryPoint(2e-70, (1.0, 0.0), (-1.0, 0.0))], activation=5.0)
    assert (caught.value.kind, caught.value.point) == ('degenerate_segment', 1)
    with pytest.raises(TrajectoryError, match='too short'):  # 1e300 rad in 1 ms: overflows
        reference([TrajectoryPoint(1.0, (0.0, 0.0), (0.0, 0.0)),
                   TrajectoryPoint(1.001, (1e300, 0.0), (0.0, 0.0))], activation=1.0)
    piece = reference([TrajectoryPoint(1e-300, (1.0, 2.0), (0.0, 0.0))], activation=0.0)
    assert at(piece, 0.0)[0].tolist() == [1.0, 2.0]
