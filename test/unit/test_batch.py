"""The batch simulator equals the scalar path: each equation, each scenario, each metric.

Every batch form of an equation is held equal to its scalar form at random states, every
scenario of random batches (laws, gains, payloads, nominal models, references, delays, misses,
durations) equal to `simulate` (trajectory to 1e-9 rad, metrics to 1e-9 relative against
`compute_metrics` of the simulated trajectory), and a diverging scenario is flagged without
touching its neighbours.
"""
from dataclasses import replace
import math

from dsmc_ros.core.batch import MAX_RECORDED_VALUES, simulate_batch
from dsmc_ros.core.batch_step import batch_equivalent_control, batch_switching_torque
from dsmc_ros.core.delay import DelayModel, miss_draws
from dsmc_ros.core.integrator import make_plant_step
from dsmc_ros.core.laws import equivalent_control, Law, switching_torque
from dsmc_ros.core.reference import SinusoidReference
from dsmc_ros.core.simulation import simulate
from dsmc_ros.core.study_metrics import (
    DEFAULT_DIVERGENCE_BOUND, STUDY_METRIC_NAMES, StudyMetricsAccumulator)
from dsmc_ros.core.two_link_arm import (
    ArmParameters, batch_dynamics_terms, make_dynamics_terms, TwoLinkArm)
from dsmc_ros.params import load_scenario
from dsmc_ros.results.metrics import compute_metrics
from harness.paths import PAPER, REALTIME
from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
import pytest

TRAJECTORY_TOLERANCE = 1e-9  # rad (and rad/s, N m for the other columns)
METRIC_TOLERANCE = 1e-9  # relative

finite = st.floats(allow_nan=False, allow_infinity=False)
arms = st.builds(ArmParameters, m1=st.floats(0.2, 5.0), m2=st.floats(0.2, 5.0),
                 l1=st.floats(0.3, 2.0), l2=st.floats(0.3, 2.0), g=st.floats(0.0, 12.0))
angles = st.floats(-math.pi, math.pi)
rates = st.floats(-5.0, 5.0)


def same_metric(batch: float, scalar: float | None) -> bool:
    """Return True if two metric values agree to METRIC_TOLERANCE.

    compute_metrics has None (null in metrics.json) where the batch has nan or inf.
    """
    if scalar is None:
        return not math.isfinite(batch)
    if math.isnan(batch) or math.isnan(scalar):
        return math.isnan(batch) and math.isnan(scalar)
    if math.isinf(batch) or math.isinf(scalar):
        return batch == scalar
    return abs(batch - scalar) <= METRIC_TOLERANCE * max(abs(scalar), 1e-300)


@settings(max_examples=60, deadline=None)
@given(arm=st.lists(arms, min_size=1, max_size=4), data=st.data(),
       sample_time=st.sampled_from([1e-4, 1e-3]), substeps=st.integers(1, 3))
def test_batch_plant_step_equals_the_scalar_plant_step_at_random_states(
        arm, data, sample_time, substeps):
    count = len(arm)
    state = np.array([data.draw(st.tuples(angles, angles, rates, rates)) for _ in arm]).T
    torque = np.array([data.draw(st.tuples(st.floats(-100, 100), st.floats(-100, 100)))
                       for _ in arm]).T
    expected = np.array([make_plant_step(a, sample_time, substeps)(*state[:, i], *torque[:, i])
                         for i, a in enumerate(arm)]).T
    batch = state.copy()
    batch_step = TwoLinkArm.stack([TwoLinkArm(a) for a in arm]).make_plant_step(sample_time,
                                                                                substeps)
    batch_step(batch, torque)
    assert batch.shape == (4, count)
    np.testing.assert_allclose(batch, expected, rtol=0, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(nominal=st.lists(arms, min_size=1, max_size=4), data=st.data(),
       sample_time=st.sampled_from([1e-4, 1e-3]))
def test_batch_laws_equal_the_scalar_laws_at_random_states(nominal, data, sample_time):
    columns = []
    for _ in nominal:
        columns.append(data.draw(st.tuples(*[st.floats(-2.0, 2.0)] * 10,
                                           st.floats(-0.99, 0.99), st.floats(-0.99, 0.99),
                                           st.floats(0.0, 60.0), st.floats(1e-3, 0.5))))
    values = np.array(columns).T
    q, previous_q = values[0:2], values[0:2] - sample_time * values[2:4]
    error, previous_error, next_reference = values[4:6], values[6:8], values[8:10]
    lambdas, gain, epsilon = values[10:12], values[12], values[13]
    models = TwoLinkArm.stack([TwoLinkArm(a) for a in nominal])
    equivalent = batch_equivalent_control(q, previous_q, error, previous_error, next_reference,
                                          lambdas, models, sample_time)
    sigma = error + lambdas * previous_error
    switching = batch_switching_torque(sigma, gain, epsilon)
    terms = batch_dynamics_terms(models.coefficients, q, values[2:4])
    for i, arm in enumerate(nominal):
        dynamics = make_dynamics_terms(arm)
        assert np.array([t[i] for t in terms]).tolist() == pytest.approx(
            dynamics(*q[:, i], *values[2:4, i]), rel=1e-14, abs=1e-12)
        expected = equivalent_control(q[:, i], previous_q[:, i], error[:, i],
                                      previous_error[:, i], next_reference[:, i],
                                      lambdas[:, i], TwoLinkArm(arm).make_inverse_dynamics(),
                                      sample_time)
        assert equivalent[:, i].tolist() == pytest.approx(expected, rel=1e-12, abs=1e-6)
        assert switching[:, i].tolist() == pytest.approx(
            switching_torque(sigma[:, i], (gain[i],) * 2, (epsilon[i],) * 2), rel=1e-14,
            abs=1e-300)


@pytest.fixture(scope='module')
def scenarios():
    """Return the realtime (Ts = 1 ms) and paper (Ts = 0.1 ms) scenarios as loaded."""
    return {1e-3: load_scenario(REALTIME), 1e-4: load_scenario(PAPER)}


@st.composite
def random_scenario(draw, base, sample_time):
    """Draw one scenario over a base (plant, controller) on `sample_time`."""
    plant, controller = base
    samples = draw(st.integers(5, 260))
    duration = samples * sample_time
    change = draw(st.one_of(st.just(-1.0), st.floats(0.0, 1.2 * duration)))
    arm = draw(arms)
    masses = draw(st.tuples(st.floats(0.3, 3.0), st.floats(0.3, 3.0)))
    delay = DelayModel(delay=draw(st.integers(0, 4)),
                       miss_probability=draw(st.sampled_from([0.0, 0.0, 0.05, 0.3])),
                       seed=draw(st.integers(0, 2**31 - 1)))
    plant = replace(
        plant, arm=arm, duration=duration, mass_change_time=change,
        mass_change_m1=masses[0], mass_change_m2=masses[1], delay=delay,
        substeps=1, initial_position=draw(st.tuples(st.floats(0.5, 1.5), st.floats(0.5, 1.3))),
        initial_velocity=draw(st.tuples(rates, rates)))
    gains = controller.gains.updated(
        law=draw(st.sampled_from(list(Law))), eta_eq=draw(st.floats(0.0, 60.0)),
        eta_sm=draw(st.floats(0.0, 60.0)), epsilon=draw(st.floats(0.002, 0.3)),
        lambdas=draw(st.tuples(st.floats(-0.9, 0.9), st.floats(-0.9, 0.9))),
        torque_limit=draw(st.sampled_from([math.inf, 40.0, 150.0])))
    nominal = draw(arms)
    reference = draw(st.one_of(st.just(controller.reference), st.builds(
        SinusoidReference, offset=st.tuples(st.floats(0.5, 1.5), st.floats(0.5, 1.5)),
        amplitude=st.tuples(st.floats(0.0, 0.4), st.floats(0.0, 0.4)),
        frequency=st.tuples(st.floats(0.0, 2.0), st.floats(0.0, 2.0)),
        phase=st.tuples(angles, angles))))
    return plant, replace(controller, gains=gains, nominal=nominal, reference=reference)


def assert_diverged_scenario_equals_simulate(plant, controller, trajectory, metrics):
    """Check a diverged batch scenario: equal to simulate up to its first runaway sample.

    simulate itself stops with a math domain error once the state overflows, so it runs only
    up to that sample; the batch's own row at that sample must be a runaway.
    """
    assert all(math.isnan(metrics[name]) for name in STUDY_METRIC_NAMES
               if name not in ('diverged', 'diverged_time'))
    runaway = round(metrics['diverged_time'] / plant.sample_time)
    assert trajectory.t[runaway] == metrics['diverged_time']
    row = trajectory.q[runaway] - trajectory.qd[runaway]
    assert (not np.all(np.isfinite(np.concatenate((row, trajectory.sigma[runaway],
                                                   trajectory.tau[runaway]))))
            or np.abs(row).max() > DEFAULT_DIVERGENCE_BOUND)
    if runaway == 0:
        return
    expected = simulate(replace(plant, duration=runaway * plant.sample_time),
                        controller).trajectory
    for column in ('q', 'dq', 'tau', 'sigma'):
        np.testing.assert_allclose(getattr(trajectory, column)[:runaway],
                                   getattr(expected, column), rtol=0,
                                   atol=TRAJECTORY_TOLERANCE, err_msg=column)
    assert compute_metrics(expected)['study_metrics']['diverged'] is False


def assert_scenario_equals_simulate(plant, controller, trajectory, metrics):
    """Check one batch scenario against simulate and compute_metrics of its trajectory."""
    if metrics['diverged']:
        assert_diverged_scenario_equals_simulate(plant, controller, trajectory, metrics)
        return
    expected = simulate(plant, controller).trajectory
    assert len(trajectory.t) == len(expected.t) == plant.sample_count
    assert np.array_equal(trajectory.t, expected.t)
    for column in ('q', 'dq', 'tau', 'sigma', 'qd'):
        np.testing.assert_allclose(getattr(trajectory, column), getattr(expected, column),
                                   rtol=0, atol=TRAJECTORY_TOLERANCE, err_msg=column)
    assert trajectory.mass_change_time == expected.mass_change_time
    assert [e.values for e in trajectory.events] == [e.values for e in expected.events]
    scalar = compute_metrics(expected)['study_metrics']
    assert list(scalar) == list(STUDY_METRIC_NAMES) == list(metrics)
    mismatched = {name: (metrics[name], scalar[name]) for name in STUDY_METRIC_NAMES
                  if not same_metric(float(metrics[name]), scalar[name])}
    assert not mismatched


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=st.data(), sample_time=st.sampled_from([1e-3, 1e-4]))
def test_every_scenario_of_a_random_batch_equals_simulate(scenarios, data, sample_time):
    # Laws (13), (16), (28), gains, payloads and their change, nominal models, references,
    # delays, misses and durations mixed in one batch on one Ts.
    batch = data.draw(st.lists(random_scenario(scenarios[sample_time], sample_time),
                               min_size=1, max_size=5))
    plants, controllers = zip(*batch)
    result = simulate_batch(plants, controllers, record=True)
    for index, (plant, controller) in enumerate(batch):
        assert_scenario_equals_simulate(plant, controller, result.trajectories[index],
                                        result.scenario_metrics(index))


def test_all_three_laws_with_delays_and_misses_equal_simulate_over_a_payload_change(scenarios):
    plant, controller = scenarios[1e-3]
    plant = replace(plant, duration=1.5, mass_change_time=0.7)
    batch = []
    for law in Law:
        for delay in (DelayModel(), DelayModel(delay=2), DelayModel(delay=1, miss_probability=0.2,
                                                                    seed=5)):
            batch.append((replace(plant, delay=delay),
                          replace(controller, gains=controller.gains.updated(law=law))))
    plants, controllers = zip(*batch)
    result = simulate_batch(plants, controllers, record=True)
    for index, (plant, controller) in enumerate(batch):
        assert_scenario_equals_simulate(plant, controller, result.trajectories[index],
                                        result.scenario_metrics(index))
    # the cases differ: the laws and the delays change the run
    assert len({round(v, 12) for v in result.metrics['rms_error'].tolist()}) == len(batch)


def test_a_scenario_does_not_depend_on_its_batch_mates(scenarios):
    plant, controller = scenarios[1e-3]
    plant = replace(plant, duration=0.4, mass_change_time=0.2)
    others = [(replace(plant, duration=0.1 * k, delay=DelayModel(delay=k)),
               replace(controller, gains=controller.gains.updated(epsilon=0.01 * k)))
              for k in range(1, 5)]
    alone = simulate_batch([plant], [controller]).scenario_metrics(0)
    for position in (0, 2, 4):
        batch = others[:position] + [(plant, controller)] + others[position:]
        together = simulate_batch(*zip(*batch)).scenario_metrics(position)
        # exactly: elementwise steps, sums in sample order
        assert together.keys() == alone.keys()
        assert all(np.array_equal(together[k], alone[k], equal_nan=True) for k in alone)


def test_a_diverging_scenario_is_flagged_and_its_neighbours_run_on(scenarios):
    plant, controller = scenarios[1e-3]
    # without realtime.yaml's command delay: the runaway answer is applied at once, so the
    # scalar run below reaches the flagged sample before its state overflows
    plant = replace(plant, duration=0.5, delay=DelayModel())
    # Computed torque (13) with a nominal model 50 times too heavy and no torque limit: u_eq
    # overcorrects and the loop runs away within a few samples at Ts = 1 ms.
    runaway = replace(controller, gains=controller.gains.updated(
        law=Law.COMPUTED_TORQUE, torque_limit=math.inf),
        nominal=replace(controller.nominal, m1=50.0, m2=50.0))
    healthy = [(replace(plant, mass_change_m1=1.0 + 0.5 * k), controller) for k in range(3)]
    batch = healthy[:1] + [(plant, runaway)] + healthy[1:]
    result = simulate_batch(*zip(*batch))
    metrics = result.scenario_metrics(1)
    assert metrics['diverged'] is True
    assert all(math.isnan(metrics[name]) for name in STUDY_METRIC_NAMES
               if name not in ('diverged', 'diverged_time'))
    # The scalar path flags the same first runaway sample (simulate itself stops with a math
    # domain error once the state overflows, so it runs just past that sample).
    until = replace(plant, duration=metrics['diverged_time'] + 2 * plant.sample_time)
    scalar = compute_metrics(simulate(until, runaway).trajectory)['study_metrics']
    assert scalar['diverged'] is True
    assert scalar['diverged_time'] == metrics['diverged_time'] < 0.1
    assert result.metrics['diverged'].tolist() == [False, True, False, False]
    # the healthy scenarios are exactly what they are without the runaway next to them
    alone = simulate_batch(*zip(*healthy))
    for name in STUDY_METRIC_NAMES:
        assert np.array_equal(result.metrics[name][[0, 2, 3]], alone.metrics[name],
                              equal_nan=name != 'diverged')


def test_batch_misses_are_the_delay_models_draws():
    # Each scenario's misses come from its own PCG64 stream, as miss_draws gives them: without
    # a delay, a miss holds the previous torque, so the held samples are the misses.
    plant, controller = load_scenario(REALTIME)
    models = [DelayModel(miss_probability=0.3, seed=seed) for seed in (1, 2)]
    plants = [replace(plant, duration=3.0, delay=model) for model in models]
    result = simulate_batch(plants, [controller] * 2, record=True)
    for model, trajectory in zip(models, result.trajectories):
        held = np.all(trajectory.tau[1:] == trajectory.tau[:-1], axis=1)
        misses = miss_draws(model, len(trajectory.t))
        assert np.array_equal(held, misses[1:])
        assert 0.2 < misses.mean() < 0.4


def test_batch_rejects_mixed_sample_times_and_oversized_recordings(scenarios):
    (fast, fast_controller), (slow, slow_controller) = scenarios[1e-4], scenarios[1e-3]
    with pytest.raises(ValueError, match='one sample time'):
        simulate_batch([fast, slow], [fast_controller, slow_controller])
    with pytest.raises(ValueError, match='one substeps'):
        simulate_batch([slow, replace(slow, substeps=2)], [slow_controller] * 2)
    with pytest.raises(ValueError, match='as many controllers'):
        simulate_batch([slow], [])
    count = MAX_RECORDED_VALUES // (8 * slow.sample_count) + 1
    with pytest.raises(ValueError, match='record fewer scenarios'):
        simulate_batch([slow] * count, [slow_controller] * count, record=True)


def test_compute_metrics_keeps_its_keys_and_adds_the_study_metrics(scenarios):
    plant, controller = scenarios[1e-4]
    trajectory = simulate(replace(plant, duration=7.0), controller).trajectory
    metrics = compute_metrics(trajectory)
    assert {'samples', 'sample_time', 'duration', 'mass_change_time', 'epsilon',
            'transient_time', 'units', 'joints', 'max_sigma_norm_after_transient',
            'fraction_sigma_within_epsilon', 'control_energy_total', 'finite',
            'events'} < set(metrics)
    study = metrics['study_metrics']
    assert list(study) == list(STUDY_METRIC_NAMES) == list(metrics['study_metric_units'])
    # the same definitions as the per-joint figures, over both joints
    joints = metrics['joints'].values()
    assert study['max_abs_error_after_change'] == max(
        j['max_abs_error_after_change'] for j in joints)
    assert study['max_abs_torque'] == max(j['max_abs_torque'] for j in joints)
    assert study['rms_error_after_change'] == pytest.approx(math.sqrt(np.mean(
        [j['rms_error_after_change'] ** 2 for j in joints])), rel=1e-12)
    assert study['control_energy'] == pytest.approx(metrics['control_energy_total'], rel=1e-12)
    assert study['torque_total_variation'] == pytest.approx(
        sum(j['torque_total_variation'] for j in joints), rel=1e-12)
    assert study['fraction_sigma_within_epsilon'] == metrics['fraction_sigma_within_epsilon']
    error = trajectory.error
    assert study['ise'] == pytest.approx(np.sum(error ** 2) * plant.sample_time, rel=1e-12)
    assert study['itae'] == pytest.approx(
        np.sum(trajectory.t[:, None] * np.abs(error)) * plant.sample_time, rel=1e-12)
    assert study['reaching_time'] == 0.0  # the paper's run starts on the reference
    assert study['diverged'] is False and study['diverged_time'] is None


def window_maxima_of(trajectory, width, windows):
    """Return max_i |e_i(k)| per window of `width` samples of a trajectory, nan past its end."""
    largest = np.abs(trajectory.error).max(axis=1)
    return np.array([largest[w * width:(w + 1) * width].max()
                     if w * width < len(largest) else np.nan for w in range(windows)])


def test_window_maxima_are_the_worst_error_of_each_window_of_the_run(scenarios):
    # Windows of 70 samples over runs of 400, 250 and 130 samples (the last window shorter,
    # the short runs' late windows empty), with a delay, misses and a payload change.
    plant, controller = scenarios[1e-3]
    plant = replace(plant, mass_change_time=0.1)
    batch = [(replace(plant, duration=0.4), controller),
             (replace(plant, duration=0.25, delay=DelayModel(delay=1, miss_probability=0.2,
                                                             seed=3)), controller),
             (replace(plant, duration=0.13),
              replace(controller, gains=controller.gains.updated(lambdas=(-0.6, 0.2))))]
    result = simulate_batch(*zip(*batch), record=True, window_samples=70)
    windows = result.window_max_abs_error
    assert windows.shape == (3, 6)  # ceil(400 / 70) windows
    for index, trajectory in enumerate(result.trajectories):
        np.testing.assert_array_equal(windows[index], window_maxima_of(trajectory, 70, 6))
        # the worst window is the run's max |e|, and the accumulator over the recorded run
        # (as compute_metrics feeds it) gives the same windows
        assert np.nanmax(windows[index]) == result.metrics['max_abs_error'][index]
        accumulator = StudyMetricsAccumulator(1e-3, [controller.gains.epsilon],
                                              [len(trajectory.t)], [100], window_samples=70)
        accumulator.add_runs(trajectory.error.T[:, np.newaxis],
                             trajectory.sigma.T[:, np.newaxis], trajectory.tau.T[:, np.newaxis],
                             trajectory.t)
        count = -(-len(trajectory.t) // 70)
        np.testing.assert_array_equal(accumulator.window_maxima()[0], windows[index, :count])
    # the windows leave the other metrics as they are
    plain = simulate_batch(*zip(*batch))
    assert plain.window_max_abs_error is None
    for name in STUDY_METRIC_NAMES:
        assert np.array_equal(plain.metrics[name], result.metrics[name], equal_nan=True)


def test_window_maxima_of_a_diverged_scenario_are_nan_and_bad_windows_are_refused(scenarios):
    plant, controller = scenarios[1e-3]
    plant = replace(plant, duration=0.3)
    runaway = replace(controller, gains=controller.gains.updated(
        law=Law.COMPUTED_TORQUE, torque_limit=math.inf),
        nominal=replace(controller.nominal, m1=50.0, m2=50.0))
    result = simulate_batch([plant, plant], [controller, runaway], window_samples=100)
    assert result.metrics['diverged'].tolist() == [False, True]
    assert np.all(np.isfinite(result.window_max_abs_error[0]))
    assert np.all(np.isnan(result.window_max_abs_error[1]))  # runs away in the first window
    # windows before the runaway's own keep their maxima: the same loop, windows of 2 samples
    result = simulate_batch([plant], [runaway], record=True, window_samples=2)
    runaway_sample = round(result.metrics['diverged_time'][0] / plant.sample_time)
    assert runaway_sample >= 4
    windows = result.window_max_abs_error[0]
    first_nan = runaway_sample // 2
    np.testing.assert_array_equal(
        windows[:first_nan], window_maxima_of(result.trajectories[0], 2, first_nan))
    assert np.all(np.isnan(windows[first_nan:]))
    for bad in (0, -5, 2.5):
        with pytest.raises(ValueError, match='window_samples'):
            simulate_batch([plant], [controller], window_samples=bad)
