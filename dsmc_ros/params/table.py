"""The parameter table of the dsmc nodes, and the parameters rclpy declares itself.

One table (`PLANT_PARAMETERS`, `CONTROLLER_PARAMETERS`, `RECORDER_PARAMETERS`) names every node
parameter with its default, unit, range and whether it can change live. The plant and the
controller declare their ROS parameters from it, the params-file loader validates against it,
and docs/ros-interface.md is generated from it (the recorder's table there is written by
hand). `RCLPY_PARAMETERS` are the ones rclpy declares on every node, which a params file may
set too.
"""
from __future__ import annotations

import math

from .spec import ParameterSpec
from ..core.delay import MAX_COMMAND_DELAY
from ..core.laws import Law, LAW_NAMES
from ..core.model import STANDARD_GRAVITY
from ..core.reference import PAPER_AMPLITUDE, PAPER_FREQUENCY, PAPER_OFFSET, PAPER_PHASE
from ..core.trajectory_spline import INTERPOLATION_METHODS
from ..core.trajectory_tolerances import STOPPED_VELOCITY_TOLERANCE
from ..interface import CONTROLLER_NODE, PLANT_NODE, RECORDER_NODE, TOPIC_TYPES

MODES = ('lockstep', 'realtime')
NOMINAL_MODELS = ('closed_form', 'robot_description')
"""Values of the controller's `nominal_model`."""
REFERENCE_TYPES = ('sinusoid', 'joint_trajectory')
"""Values of the controller's `reference_type`."""
COMMAND_INTERFACES = ('joint_commands', 'effort_commands')
DEFAULT_JOINTS = ('joint1', 'joint2')
PAPER_INITIAL_VELOCITY = (0.2 * math.pi, 0.0)

_MASS = {'minimum': 0.001, 'maximum': 1000.0}
_LENGTH = {'minimum': 0.001, 'maximum': 100.0}

KEY_FILE = ParameterSpec(
    'key_file', '', 'Run key file (64 hex digits, mode 0600; python -m dsmc_ros.runkey PATH '
    'makes one; dsmc_bringup passes the key of its run): every loop message is signed, and only '
    'messages signed with this key are used; empty: no key, the first peer of the configured '
    'name is bound', read_only=True)
"""The run key of the loop's nodes and the recorder (docs/fault-tolerance.md)."""

LOOP_PROCESS_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec('realtime_priority', 0, 'SCHED_FIFO priority of the process (0: normal '
                  'scheduling); the log says whether the OS granted it', minimum=0, maximum=99,
                  read_only=True),
    ParameterSpec('lock_memory', False, 'Lock the process memory (mlockall) so the loop never '
                  'waits for a page; the log says whether the OS granted it', read_only=True),
    ParameterSpec('shared_memory', True, 'Exchange messages over Fast DDS shared memory '
                  '(fastest, a deep queue for floods), or over UDP on the loopback only (false, '
                  'for realtime): a subscriber that is frozen (Ctrl-Z, SIGSTOP) while it holds '
                  'the lock of its shared-memory port stalls every publisher that sends to it, '
                  'this node among them', read_only=True),
    ParameterSpec('publish_history', 10000, 'Samples each per-sample publisher keeps to resend '
                  'to a reliable subscriber that missed them: deep for a reliable recorder in '
                  'lockstep, shallow in realtime, where a paused subscriber catching up would '
                  'cost the loop that many resends per topic [samples]', minimum=1,
                  maximum=100000, read_only=True),
    KEY_FILE,
)
"""The process settings of the loop's nodes (plant and controller): scheduling, memory,
transport, resend history (docs/realtime.md)."""

ROBOT_DESCRIPTION_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec('robot_description', '', 'URDF text of the arm (as robot_state_publisher '
                  "takes it); empty: the paper's closed-form arm of eq. (29) (dsmc_plant: from "
                  'm1, m2, l1, l2, g); not with robot_description_file', read_only=True),
    ParameterSpec('robot_description_file', '', 'URDF file of the arm: absolute, relative to '
                  "the working directory, or package://dsmc_ros/<path> (the package's share "
                  'directory, else its source tree); not with robot_description',
                  read_only=True),
)
"""Where a node's URDF comes from (docs/robot-models.md#urdf-robots-in-params-files)."""

PLANT_PARAMETERS: tuple[ParameterSpec, ...] = (
    *ROBOT_DESCRIPTION_PARAMETERS,
    ParameterSpec('locked_joints', [], "URDF joints held still (e.g. a gripper's fingers), "
                  'each at its locked_positions value; they leave `joints`', read_only=True,
                  element='str'),
    ParameterSpec('locked_positions', [], 'Positions of locked_joints, one each [rad or m]',
                  minimum=-100.0, maximum=100.0, read_only=True),
    ParameterSpec('joints', list(DEFAULT_JOINTS), 'Joint names, in the order of q, dq, tau: '
                  "the closed form's joint1, joint2, or exactly the URDF's moving joints in "
                  'file order (its default), locked ones left out', read_only=True,
                  joint_vector=True, element='str'),
    ParameterSpec('m1', 1.0, 'Point mass at the end of link 1 [kg] (the closed form only)',
                  **_MASS),
    ParameterSpec('m2', 1.0, 'Point mass at the end of link 2 [kg] (the closed form only)',
                  **_MASS),
    ParameterSpec('l1', 1.0, 'Length of link 1 [m] (the closed form only)', read_only=True,
                  **_LENGTH),
    ParameterSpec('l2', 1.0, 'Length of link 2 [m] (the closed form only)', read_only=True,
                  **_LENGTH),
    ParameterSpec('g', STANDARD_GRAVITY, 'Gravitational acceleration [m/s^2] (a URDF arm: '
                  'along -z)', minimum=0.0, maximum=100.0, read_only=True),
    ParameterSpec('sample_time', 0.0001, 'Sample time Ts [s]; the torque is held over each '
                  'sample', minimum=1e-6, maximum=1.0, read_only=True),
    ParameterSpec('substeps', 1, 'RK4 steps per sample', minimum=1, maximum=1000,
                  read_only=True),
    ParameterSpec('initial_position', [1.0, 0.8], 'Initial joint positions q(0), one per '
                  "joint [rad or m]; default: the paper's (closed form), zeros (URDF)",
                  minimum=-100.0, maximum=100.0, read_only=True, joint_vector=True),
    ParameterSpec('initial_velocity', list(PAPER_INITIAL_VELOCITY),
                  'Initial joint velocities dq(0), one per joint [rad/s or m/s]; default: '
                  "the paper's (closed form), zeros (URDF)", minimum=-1000.0, maximum=1000.0,
                  read_only=True, joint_vector=True),
    ParameterSpec('duration', 12.0, 'Simulation time after which the plant exits [s]',
                  minimum=0.0, maximum=1e6, exclusive_minimum=True, read_only=True),
    ParameterSpec('mode', 'lockstep', 'lockstep: wait for the command answering each state; '
                  'realtime: a tick every Ts of wall time, with a deadline for each answer',
                  read_only=True, choices=MODES),
    ParameterSpec('command_interface', 'joint_commands', 'joint_commands: '
                  'sensor_msgs/JointState on joint_commands, stamped with the state it answers '
                  '(applied to that state only); effort_commands: std_msgs/Float64MultiArray on '
                  'effort_controller/commands (ros2_control convention, unstamped: paired with '
                  'the state before it)', read_only=True, choices=COMMAND_INTERFACES),
    ParameterSpec('controller_name', CONTROLLER_NODE, 'Node whose commands are applied: the '
                  'plant binds to its publisher and rejects every other; empty: the first '
                  'publisher of a valid command', read_only=True),
    ParameterSpec('command_delay', 0, 'd: the answer to state k - d is held over [t_k, t_k+1) '
                  "(0: the paper's loop) [samples]", minimum=0, maximum=MAX_COMMAND_DELAY,
                  read_only=True),
    ParameterSpec('command_miss_probability', 0.0, 'Probability that the answer due at a sample '
                  'counts as missed (the torque is held): a model of late answers',
                  minimum=0.0, maximum=1.0, read_only=True),
    ParameterSpec('command_miss_seed', 0, 'Seed of the modelled misses (PCG64)', minimum=0,
                  maximum=2**31 - 1, read_only=True),
    ParameterSpec('start_timeout', 10.0, 'realtime: wall time to wait for the answer to '
                  'sample 0 once the controller is found, else exit 4 [s]', minimum=0.1,
                  maximum=3600.0, read_only=True),
    ParameterSpec('velocity_warn_bound', 50.0, 'Joint speed |dq| beyond which the status '
                  'turns WARN [rad/s]', minimum=0.0, maximum=1e4, exclusive_minimum=True),
    *LOOP_PROCESS_PARAMETERS,
    ParameterSpec('command_timeout', 0.5, 'Wall time without a valid command before the '
                  'watchdog applies zero torque (realtime) or re-publishes the state and '
                  'holds simulation time (lockstep) [s]', minimum=0.001, maximum=3600.0),
    ParameterSpec('mass_change_time', 6.0, 'Simulation time of the scheduled payload change '
                  '[s]; negative disables it', minimum=-1.0, maximum=1e6, read_only=True),
    ParameterSpec('mass_change_m1', 1.5, 'm1 after a payload change [kg] (the closed form, '
                  'unless mass_change_links or payload_frame is set)', **_MASS),
    ParameterSpec('mass_change_m2', 1.25, 'm2 after a payload change [kg] (the closed form, '
                  'unless mass_change_links or payload_frame is set)', **_MASS),
    ParameterSpec('mass_change_links', [], 'Links whose masses a payload change sets (any '
                  'robot; the closed form: link1, link2), to mass_change_link_masses',
                  element='str'),
    ParameterSpec('mass_change_link_masses', [], 'New masses of mass_change_links, one each '
                  '[kg]', minimum=0.0, maximum=1000.0),
    ParameterSpec('payload_frame', '', 'Link or frame where a payload change adds a point '
                  'mass of payload_mass (any robot; the closed form: link2 or tool); empty: '
                  'none'),
    ParameterSpec('payload_mass', 0.0, 'Mass of the payload at payload_frame [kg] (0: none)',
                  minimum=0.0, maximum=1000.0),
    ParameterSpec('payload_offset', [0.0, 0.0, 0.0], 'Position of the payload in '
                  'payload_frame [m]', minimum=-100.0, maximum=100.0, length=3),
    ParameterSpec('torque_limit', 200.0, 'Largest accepted |effort command| per joint [N m or '
                  'N]; larger commands are saturated to it; default: 200 (closed form), the '
                  "URDF's <limit effort> (1e6 without one)", minimum=0.0, maximum=1e6,
                  exclusive_minimum=True, per_joint=True),
    ParameterSpec('start_subscribers', 1, 'Matched joint_states subscribers to wait for before '
                  'the first sample (the controller; 2 with a recorder, whose /clock and '
                  'mass_change subscriptions are awaited too)', minimum=1, maximum=100,
                  read_only=True),
    ParameterSpec('start_recorder', '', 'Node name of a recorder to wait for as well before '
                  "the first sample ('' = none by name): its joint_states, /clock and "
                  "mass_change subscriptions in the graph, so a stranger's cannot make up "
                  'start_subscribers (dsmc_bringup: dsmc_recorder)', read_only=True),
)

CONTROLLER_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec('nominal_model', NOMINAL_MODELS[0], 'Nominal model of laws (13), (16): '
                  'closed_form = eq. (29) from nominal_m1 ... nominal_g; robot_description = '
                  "the URDF of this node's robot_description(_file), else the plant's "
                  '(its robot_description topic)', read_only=True, choices=NOMINAL_MODELS),
    *ROBOT_DESCRIPTION_PARAMETERS,
    ParameterSpec('joints', list(DEFAULT_JOINTS), 'Joint names, in the order of q, tau: the '
                  "plant's; joint_states are matched by name; default with nominal_model "
                  "robot_description: the model's joints", read_only=True, joint_vector=True,
                  element='str'),
    ParameterSpec('law', Law.MODEL_FREE_DSMC.value, 'Control law: model_free_dsmc = eq. (28), '
                  'dsmc = eq. (16), computed_torque = eq. (13)', choices=LAW_NAMES),
    ParameterSpec('eta_eq', 27.5, 'eta_eq of eq. (27) [N m], every joint or one per joint; '
                  'eq. (28) uses eta_eq + eta_sm', minimum=0.0, maximum=1e6, per_joint=True),
    ParameterSpec('eta_sm', 27.5, 'eta_sm of eq. (17) [N m], every joint or one per joint',
                  minimum=0.0, maximum=1e6, per_joint=True),
    ParameterSpec('epsilon', 0.03, 'Boundary-layer width epsilon of eq. (17) [rad], every '
                  'joint or one per joint (docs/paper-decisions.md)', minimum=0.0,
                  maximum=100.0, exclusive_minimum=True, per_joint=True),
    ParameterSpec('lambda', [-0.4, -0.4], 'Diagonal of Lambda in sigma(k) = e(k) + Lambda '
                  'e(k-1), eq. (8): every joint or one per joint (dimensionless); the default '
                  'is -0.4 for every joint', minimum=-1.0, maximum=1.0, exclusive_minimum=True,
                  exclusive_maximum=True, per_joint=True),
    ParameterSpec('sample_time', 0.0001, "Sample time Ts [s]; must equal the plant's",
                  minimum=1e-6, maximum=1.0, read_only=True),
    ParameterSpec('reference_offset', list(PAPER_OFFSET), 'Reference offset per joint [rad]; '
                  "the default is the paper's two joints'", minimum=-100.0, maximum=100.0,
                  joint_vector=True),
    ParameterSpec('reference_amplitude', list(PAPER_AMPLITUDE),
                  'Reference amplitude per joint [rad]', minimum=-100.0, maximum=100.0,
                  joint_vector=True),
    ParameterSpec('reference_frequency', list(PAPER_FREQUENCY),
                  'Reference frequency per joint [Hz]', minimum=0.0, maximum=1000.0,
                  joint_vector=True),
    ParameterSpec('reference_phase', list(PAPER_PHASE), 'Reference phase per joint [rad]',
                  minimum=-100.0, maximum=100.0, joint_vector=True),
    ParameterSpec('reference_type', REFERENCE_TYPES[0], "Reference: sinusoid = the paper's "
                  '(reference_offset ... reference_phase); joint_trajectory = '
                  'trajectory_msgs/JointTrajectory on ~/joint_trajectory and trajectory_file, '
                  'holding the position measured at start until one comes '
                  '(docs/trajectories.md)', read_only=True, choices=REFERENCE_TYPES),
    ParameterSpec('trajectory_file', '', 'joint_trajectory: a trajectory file (YAML with '
                  "JointTrajectory's fields, or CSV of waypoints; a path, or "
                  'package://dsmc_ros/<path>) submitted at the first state; empty: none',
                  read_only=True),
    ParameterSpec('trajectory_publishers', [], 'joint_trajectory: nodes whose trajectories '
                  'are taken (plain or fully qualified names); empty: every publisher, as '
                  "JTC takes them; others' are rejected (joint_trajectory_publisher)",
                  read_only=True, element='str'),
    ParameterSpec('allow_partial_joints_goal', False, "JTC's: accept trajectories of a subset "
                  'of the joints (the others hold their current command)', read_only=True),
    ParameterSpec('allow_nonzero_velocity_at_trajectory_end', False, "JTC's: accept a last "
                  'point with a non-zero velocity', read_only=True),
    ParameterSpec('interpolation_method', INTERPOLATION_METHODS[0], "JTC's: splines = linear, "
                  'cubic or quintic per segment by what its points carry; none = steps',
                  read_only=True, choices=INTERPOLATION_METHODS),
    ParameterSpec('constraints.stopped_velocity_tolerance', STOPPED_VELOCITY_TOLERANCE,
                  "JTC's: goal tolerance of every joint's velocity [rad/s] (0: not checked)",
                  minimum=0.0, maximum=1e6, read_only=True),
    ParameterSpec('constraints.goal_time', 0.0, "JTC's: time after the last point by which "
                  'the goal tolerance must be met, else the trajectory fails [s] (0: no '
                  'limit)', minimum=0.0, maximum=1e6, read_only=True),
    ParameterSpec('constraints.trajectory', 0.0, "JTC's constraints.<joint>.trajectory: path "
                  'position tolerance [rad or m], every joint or one per joint (0: not checked)',
                  minimum=0.0, maximum=1e6, read_only=True, per_joint=True),
    ParameterSpec('constraints.goal', 0.0, "JTC's constraints.<joint>.goal: goal position "
                  'tolerance [rad or m], every joint or one per joint (0: not checked)',
                  minimum=0.0, maximum=1e6, read_only=True, per_joint=True),
    ParameterSpec('nominal_m1', 1.0, 'Nominal m1 of the model in eq. (14) [kg]', **_MASS),
    ParameterSpec('nominal_m2', 1.0, 'Nominal m2 of the model in eq. (14) [kg]', **_MASS),
    ParameterSpec('nominal_l1', 1.0, 'Nominal l1 of the model in eq. (14) [m]', **_LENGTH),
    ParameterSpec('nominal_l2', 1.0, 'Nominal l2 of the model in eq. (14) [m]', **_LENGTH),
    ParameterSpec('nominal_g', STANDARD_GRAVITY, 'Nominal g of the model in eq. (14) '
                  "[m/s^2]; also the gravity of this node's own URDF", minimum=0.0,
                  maximum=100.0),
    ParameterSpec('torque_limit', 150.0, 'Torque saturation of the command [N m], every joint '
                  "or one per joint; default: 150 (closed form), the URDF's <limit effort> "
                  '(nominal_model robot_description)', minimum=0.0, maximum=1e6,
                  exclusive_minimum=True, per_joint=True),
    ParameterSpec('state_timeout', 1.0, 'Wall time without a valid joint_states message '
                  'after which the controller stops commanding [s]',
                  minimum=0.001, maximum=3600.0),
    ParameterSpec('start_subscribers', 1, 'Matched subscribers of the command topic to wait '
                  'for before answering the first state (the plant; 2 with a recorder, which '
                  'must then also match reference and sliding_surface)', minimum=1,
                  maximum=100, read_only=True),
    ParameterSpec('start_recorder', '', 'Node name of a recorder to wait for as well before '
                  "answering the first state ('' = none by name): its subscriptions of "
                  'joint_commands, effort_controller/commands, reference and sliding_surface in '
                  "the graph, so a stranger's cannot make up start_subscribers (dsmc_bringup: "
                  'dsmc_recorder)', read_only=True),
    ParameterSpec('plant_name', PLANT_NODE, 'Node whose joint_states are answered: the '
                  'controller binds to its publisher and rejects every other; empty: the first '
                  'publisher of a valid state', read_only=True),
    ParameterSpec('max_sample_gap', 10, 'Largest forward jump of the stamp from one answered '
                  'state to the next; a larger jump is rejected [samples]', minimum=1,
                  maximum=100000),
    ParameterSpec('error_warn_bound', 0.1, 'Tracking error |e| beyond which the status turns '
                  'WARN [rad]', minimum=0.0, maximum=1000.0, exclusive_minimum=True),
    ParameterSpec('sigma_warn_bound', 0.1, 'Sliding surface ||sigma|| beyond which the status '
                  'turns WARN [rad]', minimum=0.0, maximum=1000.0, exclusive_minimum=True),
    *LOOP_PROCESS_PARAMETERS,
)

STORAGES = ('mcap', 'sqlite3')

RECORDER_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec('topics', list(TOPIC_TYPES), 'Topics to record (relative names resolve in '
                  "the recorder's namespace); the types of the dsmc topics are built in, other "
                  'topics are subscribed once they appear in the graph', read_only=True),
    ParameterSpec('bag_path', '', 'Bag directory to create (must not exist), relative to the '
                  'working directory; empty: bags/dsmc_<YYYYmmdd_HHMMSS> (local time at start)',
                  read_only=True),
    ParameterSpec('storage', 'mcap', 'Storage plugin of the bag', read_only=True,
                  choices=STORAGES),
    ParameterSpec('queue_depth', 10000, 'History depth of every subscription [messages]',
                  minimum=1, maximum=100000, read_only=True),
    ParameterSpec('flush_period', 0.2, 'Period of writing pending data to disk [s]: at most '
                  'this much recording is lost when the recorder is killed', minimum=0.01,
                  maximum=10.0, read_only=True),
    ParameterSpec('reliable', True, 'Subscribe to the per-sample topics reliably (lockstep: a '
                  'slow recorder slows the loop and loses nothing) or best effort (realtime: the '
                  'loop never does work for the recorder; what it cannot take in time is lost '
                  'and counted)', read_only=True),
    ParameterSpec('max_message_bytes', 1048576, 'Largest message written to the bag [bytes] '
                  '(robot_description: at least 16 MiB, the largest text the controller takes); '
                  "a larger one (nobody's arm: a stranger's 100,000-joint JointState) is counted "
                  'and logged, not written, so a flood of them cannot fill the disk; 0: no limit',
                  minimum=0, maximum=2**31 - 1, read_only=True),
    ParameterSpec('shared_memory', False, 'Receive over Fast DDS shared memory, or over UDP on '
                  'the loopback only (false): a frozen or starved recorder holding the lock of a '
                  'shared-memory port stalls its publishers, and Fast DDS may not resume sending '
                  'to a port it found frozen', read_only=True),
    ParameterSpec('viewer_bag', True, 'Also write the companion viewer bag <bag_path>_viewer '
                  '(MCAP) while recording: /robot_description, /tf_static, and /tf and '
                  '/dsmc_viewer/tracking (e, tau) at 50 Hz of simulation time from the (signed) '
                  'joint states and references, for Foxglove and RViz', read_only=True),
    ParameterSpec('plant_name', PLANT_NODE, 'Without a run key: the node whose joint_states, '
                  'robot_description and parameter record the viewer bag takes, each topic '
                  'bound to its publisher as the controller binds the plant (every message is '
                  'recorded); empty: the first publisher', read_only=True),
    ParameterSpec('controller_name', CONTROLLER_NODE, 'Without a run key: the node whose '
                  'references the viewer bag takes for e, bound likewise; empty: the first '
                  'publisher', read_only=True),
    KEY_FILE,
)
"""The recorder's parameters (docs/ros-interface.md documents them by hand)."""

RCLPY_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec('use_sim_time', False, 'rclpy: the node clock follows /clock'),
    ParameterSpec('start_type_description_service', True,
                  'rclpy: start the ~/get_type_description service', read_only=True),
)
"""The parameters rclpy 7.1.6 declares on every node itself (TimeSource, TypeDescriptionService).

A params file may set them for any node; rclpy refuses a value of another type.
"""
RCLPY_PARAMETER_PREFIXES = ('qos_overrides.',)
"""Names rclpy declares for publishers and subscriptions created with QoS overriding options.

The dsmc nodes create none, so rclpy ignores such values; a params file may carry them.
"""

JOINT_CONSTRAINT_FIELDS = {
    'trajectory': "JTC's path position tolerance of joint {joint} [rad or m] (0: not checked); "
                  'over constraints.trajectory',
    'goal': "JTC's goal position tolerance of joint {joint} [rad or m] (0: not checked); over "
            'constraints.goal'}
"""The per-joint constraints of JTC, `constraints.<joint>.trajectory` and `.goal`."""


def joint_constraint_spec(name: str) -> ParameterSpec | None:
    """Return the spec of JTC's `constraints.<joint>.trajectory` / `.goal`, or None.

    Their names depend on the robot's joints, so they are not rows of the table: the
    controller declares them once its joints are known, the loader checks them as these specs
    say, and `trajectory_settings` refuses a joint that is not the controller's.
    """
    prefix, _, rest = name.partition('.')
    joint, _, field = rest.rpartition('.')
    if prefix != 'constraints' or not joint or field not in JOINT_CONSTRAINT_FIELDS:
        return None
    return ParameterSpec(name, 0.0, JOINT_CONSTRAINT_FIELDS[field].format(joint=joint),
                         minimum=0.0, maximum=1e6, read_only=True)


SPECS: dict[str, dict[str, ParameterSpec]] = {
    PLANT_NODE: {spec.name: spec for spec in PLANT_PARAMETERS},
    CONTROLLER_NODE: {spec.name: spec for spec in CONTROLLER_PARAMETERS},
    RECORDER_NODE: {spec.name: spec for spec in RECORDER_PARAMETERS},
}
"""The parameter table of every dsmc node, by node name."""
RCLPY_SPECS: dict[str, ParameterSpec] = {spec.name: spec for spec in RCLPY_PARAMETERS}
