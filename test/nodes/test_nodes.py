"""Plant and controller nodes in-process: determinism, live retuning, the mass-change service."""
from __future__ import annotations

from dataclasses import replace
import time

from dsmc_ros.core.laws import DiscreteSlidingModeController
from dsmc_ros.core.simulation import simulate
from dsmc_ros.nodes.controller import DsmcController
from dsmc_ros.nodes.plant import DsmcPlant
from dsmc_ros.params import load_scenario
from harness.paths import PAPER
from harness.ros import params_file_args, ros_harness, start_loop, unique_states
import numpy as np
import pytest
from rcl_interfaces.msg import ParameterEvent
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from std_srvs.srv import Trigger


def test_lockstep_loop_reproduces_dsmc_sim(tmp_path):
    duration = 0.3
    with ros_harness() as harness:
        plant, controller, tap = start_loop(harness, duration)
        assert harness.spin_until(lambda: plant.finished, timeout=60.0)
        assert plant.exit_code == 0
        harness.spin_for(0.2)  # the tap's last messages
    plant_config, controller_config = load_scenario(PAPER)
    trajectory = simulate(plant_config, controller_config, duration=duration).trajectory
    samples = len(trajectory.t)
    tap.states = unique_states(tap.states)
    assert len(tap.states) == samples + 1  # states 0..N
    positions = np.array([list(s.position) for s in tap.states[:samples]])
    velocities = np.array([list(s.velocity) for s in tap.states[:samples]])
    commands = np.array(tap.commands[:samples])
    # bit for bit: the nodes run the very same float operations as dsmc_sim, in the same order
    assert np.array_equal(positions, trajectory.q)
    assert np.array_equal(velocities, trajectory.dq)
    assert np.array_equal(commands, trajectory.tau)
    # effort of state k+1 is the torque applied over [t_k, t_k+1)
    efforts = np.array([list(s.effort) for s in tap.states[1:samples + 1]])
    assert np.array_equal(efforts, commands)
    stamps = [s.header.stamp.sec + 1e-9 * s.header.stamp.nanosec for s in tap.states]
    assert stamps == pytest.approx(np.arange(samples + 1) * 1e-4, abs=1e-9)


def replay(states, commands, gains_before, gains_after, switch):
    """Torques the law gives for recorded states with gains switching at sample `switch`."""
    _, config = load_scenario(PAPER)
    controller = DiscreteSlidingModeController(gains_before, config.nominal, 1e-4)
    times = np.arange(-1, len(states) + 1) * 1e-4
    reference, _, _ = config.reference.evaluate(times)
    controller.start(states[0].position, states[0].velocity, reference[0])
    torques = []
    for k, state in enumerate(states):
        if k == switch:
            controller.gains = gains_after
        q1, q2 = state.position
        torques.append(controller.update(q1, q2, *reference[k + 1], *reference[k + 2])[:2])
    return np.array(torques)


def test_live_retune_changes_torque_from_the_next_sample_and_rejects_bad_values():
    with ros_harness() as harness:
        plant, controller, tap = start_loop(harness, 1.0)
        client = AsyncParameterClient(harness.node('tuner'), 'dsmc_controller')
        assert client.wait_for_services(timeout_sec=10.0)
        assert harness.spin_until(lambda: len(tap.commands) > 200, timeout=30.0)
        result = harness.call(client.set_parameters([Parameter('epsilon', value=0.05)]))
        assert result.results[0].successful
        # a rejected value reports its reason and changes nothing
        bad = harness.call(client.set_parameters([Parameter('epsilon', value=0.0)]))
        assert not bad.results[0].successful and 'epsilon' in bad.results[0].reason
        wrong = harness.call(client.set_parameters([Parameter('lambda', value=[1.5, 0.0])]))
        assert not wrong.results[0].successful and 'lambda' in wrong.results[0].reason
        assert controller.get_parameter('epsilon').value == 0.05
        assert controller.controller.gains.lambdas == load_scenario(PAPER)[1].gains.lambdas
        assert harness.spin_until(lambda: plant.finished, timeout=60.0)
        harness.spin_for(0.2)
    states = unique_states(tap.states)[:len(tap.commands)]
    commands = np.array(tap.commands)
    _, config = load_scenario(PAPER)
    old = config.gains
    new = old.updated(epsilon=0.05)
    unchanged = replay(states, commands, old, old, switch=-1)
    first_different = int(np.argmax(np.any(unchanged != commands, axis=1)))
    assert 200 < first_different < len(commands) - 100
    # exactly the new law from that sample on, exactly the old one before it
    assert np.array_equal(replay(states, commands, old, new, first_different), commands)


def test_mass_change_service_and_schedule_share_one_path():
    with ros_harness() as harness:
        events: list[ParameterEvent] = []
        watcher = harness.node('watcher')
        watcher.create_subscription(ParameterEvent, '/parameter_events', events.append, 100)
        plant, controller, tap = start_loop(harness, 0.5, plant_extra={
            'mass_change_time': 0.3, 'mass_change_m1': 1.5, 'mass_change_m2': 1.25})
        client = watcher.create_client(Trigger, 'dsmc_plant/apply_mass_change')
        assert client.wait_for_service(timeout_sec=10.0)
        assert harness.spin_until(lambda: len(tap.commands) > 100, timeout=30.0)
        # the service applies the configured payload now; set it to something else first
        setter = AsyncParameterClient(watcher, 'dsmc_plant')
        assert setter.wait_for_services(timeout_sec=10.0)
        harness.call(setter.set_parameters([Parameter('mass_change_m1', value=2.0)]))
        response = harness.call(client.call_async(Trigger.Request()))
        assert response.success, response.message
        assert plant.plant.arm.m1 == 2.0 and plant.plant.arm.m2 == 1.25
        service_sample = int(response.message.split('from sample ')[1].split()[0])
        harness.call(setter.set_parameters([Parameter('mass_change_m1', value=1.5)]))
        assert harness.spin_until(lambda: plant.finished, timeout=60.0)
        harness.spin_for(0.3)
        assert (plant.plant.arm.m1, plant.plant.arm.m2) == (1.5, 1.25)
    sources = [{kv.key: kv.value for kv in e.status[0].values}['source']
               for e in tap.mass_events]
    assert sources == ['initial', 'service', 'scheduled']
    stamps = [e.header.stamp.sec + 1e-9 * e.header.stamp.nanosec for e in tap.mass_events]
    assert stamps[1] == pytest.approx(service_sample * 1e-4)
    assert stamps[2] == pytest.approx(0.3)
    changed = [p.name for e in events if e.node == '/dsmc_plant' for p in e.changed_parameters]
    assert changed.count('m1') == 2 and changed.count('m2') == 2


def test_plant_rejects_bad_mass_values_and_read_only_changes():
    with ros_harness() as harness:
        plant = harness.add(DsmcPlant(context=harness.context, cli_args=params_file_args()))
        for name, value in [('m1', 0.0), ('m1', -1.0), ('m2', float('nan')),
                            ('m2', float('inf')), ('m1', 1e9), ('m1', 'heavy')]:
            try:
                result = plant.set_parameters([Parameter(name, value=value)])[0]
                assert not result.successful, (name, value)
            except Exception as error:  # rclpy refuses a type change before our callback
                assert 'type' in str(error).lower(), error
        assert (plant.plant.arm.m1, plant.plant.arm.m2) == (1.0, 1.0)
        result = plant.set_parameters([Parameter('sample_time', value=0.01)])[0]
        assert not result.successful and 'read-only' in result.reason
        assert plant.diagnostics.counts['parameters'] >= 4


def test_paper_config_matches_node_defaults_where_it_should():
    plant_config, controller_config = load_scenario(PAPER)
    with ros_harness() as harness:
        plant = harness.add(DsmcPlant(context=harness.context, cli_args=params_file_args()))
        controller = harness.add(DsmcController(context=harness.context,
                                                cli_args=params_file_args()))
        assert plant.config == plant_config
        assert controller.controller.gains == controller_config.gains
        assert controller.reference == controller_config.reference
        assert replace(plant_config, duration=1.0).sample_count == 10_000


def test_dsmc_param_retunes_a_running_loop_from_the_next_sample(capsys):
    """`dsmc_param set` (the ros2 param set path) while the lockstep loop runs."""
    import threading

    from dsmc_ros.cli.param import main as dsmc_param
    with ros_harness() as harness:
        plant, controller, tap = start_loop(harness, 1.0)
        stop = threading.Event()

        def spin() -> None:
            while not stop.is_set() and not plant.finished:
                harness.spin_some()

        spinner = threading.Thread(target=spin, daemon=True)
        spinner.start()
        try:
            deadline = time.monotonic() + 30.0
            while len(tap.commands) < 200 and time.monotonic() < deadline:
                time.sleep(0.01)
            assert dsmc_param(['set', '/dsmc_controller', 'epsilon', '0.05']) == 0
            assert 'Set parameter successful' in capsys.readouterr().out
            assert dsmc_param(['set', '/dsmc_controller', 'epsilon', '0.0']) == 1
            refused = capsys.readouterr()
            assert 'epsilon must be 0 < x <= 100, got 0.0' in refused.out + refused.err
            assert dsmc_param(['set', 'dsmc_controller', 'lambda', '[1.0, 0.5]']) == 1
            assert 'lambda' in ''.join(capsys.readouterr())
            assert dsmc_param(['get', '/dsmc_controller', 'epsilon']) == 0
            assert '0.05' in capsys.readouterr().out
            spinner.join(timeout=180.0)  # 10,000 samples in this process, on a loaded machine
        finally:
            stop.set()
            spinner.join(timeout=10.0)
        assert plant.finished
        harness.spin_for(0.2)
    states = unique_states(tap.states)[:len(tap.commands)]
    commands = np.array(tap.commands)
    _, config = load_scenario(PAPER)
    old, new = config.gains, config.gains.updated(epsilon=0.05)
    unchanged = replay(states, commands, old, old, switch=-1)
    first_different = int(np.argmax(np.any(unchanged != commands, axis=1)))
    assert 200 < first_different < len(commands) - 100
    assert np.array_equal(replay(states, commands, old, new, first_different), commands)
    assert controller.controller.gains.lambdas == config.gains.lambdas
