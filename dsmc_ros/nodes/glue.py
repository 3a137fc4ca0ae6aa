"""rclpy glue shared by the nodes: parameters from the spec table, QoS, time, diagnostics.

The hot-path wait sets are in dsmc_ros.nodes.waitset.
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
import math
import time
from typing import Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult)
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)

from ..params import ParameterSpec

STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
"""Reliable, the last 10 (test taps and tools)."""

INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
"""The nodes' hot inputs (the controller's joint_states, the plant's commands): reliable, the
last 1,000, so that a flood of strangers' messages arriving between two drains of the queue
cannot push the peer's message out (a stranger's message costs a take and a GID comparison, no
deserialization: some 10 us). Bounded, so a flood cannot grow the memory without end (1,000
small messages: a few hundred kB)."""


def stream_qos(history: int) -> QoSProfile:
    """Return the QoS of the per-sample publishers: reliable, the last `history` samples.

    The default history (parameter publish_history, 10,000: about 3 s at 3,000 samples/s) lets
    a subscriber stalled for a while (a recorder on a loaded machine; a 1.2 s stall was seen)
    still get every sample: a reliable writer re-sends only what its history still holds. In
    realtime a shallow one bounds what a paused reliable subscriber's catch-up costs the loop.
    """
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=history,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


EVENT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Mass-change events: late joiners (a recorder started later) still get them."""

_TYPES = {'bool': ParameterType.PARAMETER_BOOL, 'float': ParameterType.PARAMETER_DOUBLE,
          'int': ParameterType.PARAMETER_INTEGER, 'str': ParameterType.PARAMETER_STRING,
          'float_list': ParameterType.PARAMETER_DOUBLE_ARRAY,
          'str_list': ParameterType.PARAMETER_STRING_ARRAY}


def _per_joint(spec: ParameterSpec) -> bool:
    """Return True for a per-joint parameter: one double for every joint, or one per joint.

    Declared with dynamic typing, its value checked by the spec (`ParameterSpec.check`) and its
    length by the node, which knows the joint count (docs/ros-interface.md).
    """
    return bool(getattr(spec, 'per_joint', False))


def _dynamic(spec: ParameterSpec) -> bool:
    """Return True for a parameter rclpy must not type by its default.

    A per-joint parameter takes a double or a double array; and rclpy types an empty list
    default as a byte array, which would refuse every list a params file gives it.
    """
    return _per_joint(spec) or (isinstance(spec.default, (list, tuple)) and not spec.default)


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """Return the descriptor of a spec: description with unit and range, read_only, ranges."""
    kind = spec.kind
    text = spec.description
    if kind != 'str_list':
        text = f'{text}; range: {spec.range_text()}'
    if spec.read_only:
        text = f'{text} (read-only: fixed at start-up)'
    if _dynamic(spec):  # typed on set by the spec's check (check_parameters)
        result = ParameterDescriptor(name=spec.name, description=text,
                                     read_only=spec.read_only, dynamic_typing=True)
    else:
        result = ParameterDescriptor(name=spec.name, type=_TYPES[kind], description=text,
                                     read_only=spec.read_only)
    if (kind == 'float' or _per_joint(spec)) and spec.minimum is not None \
            and spec.maximum is not None:
        # rclpy applies it to a double; a per-joint list is checked by the spec
        result.floating_point_range = [FloatingPointRange(
            from_value=float(spec.minimum), to_value=float(spec.maximum), step=0.0)]
    elif kind == 'int' and spec.minimum is not None and spec.maximum is not None:
        result.integer_range = [IntegerRange(
            from_value=int(spec.minimum), to_value=int(spec.maximum), step=1)]
    if spec.choices:
        result.additional_constraints = f'one of: {", ".join(spec.choices)}'
    return result


def declare_parameters(node: Node, specs: Iterable[ParameterSpec],
                       defaults: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Declare every spec'd parameter (overrides from --params-file apply); return values.

    `defaults` replaces the table's default of some parameters (a robot's joints, say).
    """
    values = {}
    for spec in specs:
        default = spec.default if defaults is None else defaults.get(spec.name, spec.default)
        parameter = node.declare_parameter(spec.name, default, descriptor(spec))
        values[spec.name] = parameter.value
    return values


def check_parameters(
    specs: Mapping[str, ParameterSpec], parameters: Sequence[Parameter],
) -> SetParametersResult:
    """On-set validation against the spec table: type, finiteness, range, choices, length."""
    for parameter in parameters:
        spec = specs.get(parameter.name)
        if spec is None:
            continue  # e.g. use_sim_time: rclpy's own parameters validate themselves
        value = parameter.value
        if parameter.type_ == Parameter.Type.DOUBLE_ARRAY or isinstance(value, (tuple,)):
            value = list(value)
        elif hasattr(value, 'tolist'):
            value = value.tolist()
        reason = spec.check(value)
        if reason:
            return SetParametersResult(successful=False, reason=reason)
    return SetParametersResult(successful=True)


def plain_value(value: Any) -> Any:
    """Parameter value as plain Python (arrays become lists)."""
    if hasattr(value, 'tolist'):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    return value


def stamp_to_seconds(stamp: Time) -> float:
    """builtin_interfaces/Time as seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def seconds_to_stamp(seconds: float) -> Time:
    """Seconds (>= 0) as builtin_interfaces/Time, rounded to the nanosecond."""
    nanoseconds = round(seconds * 1e9)
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def coerce_integer(specs: Mapping[str, ParameterSpec], parameter: Parameter) -> Parameter:
    """Return an integer (array) for a float (array) parameter as that float (array).

    The decision of docs/ros-interface.md: `m1: 1` in a params file, `-p m1:=1` and
    `ros2 param set /dsmc_controller lambda "[0, 0]"` mean 1.0 and [0.0, 0.0], as they do
    for dsmc_sim. Anything else is returned as it is (and validated as usual).
    """
    spec = specs.get(parameter.name)
    if spec is None:
        return parameter
    per_joint = _per_joint(spec)
    if (spec.kind == 'float' or per_joint) and parameter.type_ == Parameter.Type.INTEGER:
        return Parameter(parameter.name, Parameter.Type.DOUBLE, float(parameter.value))
    if (spec.kind == 'float_list' or per_joint) \
            and parameter.type_ == Parameter.Type.INTEGER_ARRAY:
        return Parameter(parameter.name, Parameter.Type.DOUBLE_ARRAY,
                         [float(value) for value in parameter.value])
    return parameter


def all_finite(values: Iterable[float]) -> bool:
    """Return True if every value is a finite float."""
    return all(math.isfinite(v) for v in values)


def subscribing_nodes(node: Node, publisher: Any, name: str) -> set[tuple[str, str]]:
    """Return (namespace, name) of every node named `name` that subscribes `publisher`'s topic.

    From the graph, which shows an endpoint once it is discovered: the start gates that must
    not count a stranger's subscriptions wait for a recorder by its name.
    """
    return {(info.node_namespace, info.node_name)
            for info in node.get_subscriptions_info_by_topic(publisher.topic_name)
            if info.node_name == name}


def wait_for_acknowledgements(node: Node, publishers: Iterable[Any], timeout: float) -> None:
    """Wait up to `timeout` [s] in all until every subscriber acknowledged what `publishers` sent.

    The nodes call it at the end, so a reliable subscriber (the recorder) gets the last samples;
    each publisher whose subscribers did not acknowledge in time is logged.
    """
    deadline = time.monotonic() + timeout
    for publisher in publishers:
        remaining = max(deadline - time.monotonic(), 0.0)
        if not publisher.wait_for_all_acked(Duration(seconds=remaining)):
            node.get_logger().warning(
                f'{publisher.topic_name}: not every subscriber acknowledged the last messages '
                f'within {timeout:g} s')


class CountedParametersNode(Node):
    """A Node with the parameters of a spec table, whose refused changes are counted.

    It declares every parameter of `specs` (params-file overrides apply) into `_values`, and
    counts refusals on /diagnostics: rclpy refuses some values itself (type, descriptor range,
    read_only) before the node's on-set callback runs; counting here, where `ros2 param set`
    (the parameter service) and in-process callers both arrive, sees every refusal once.

    The parameters named in `late` wait for `declare_late`: their defaults depend on the robot
    (a URDF's joints and effort limits), which the node knows only once it has built its
    configuration from `given_values`.

    Args:
        node_name: The node's name.
        specs: Its parameters.
        counters: Its /diagnostics counters besides `parameters`.
        late: Parameters declared by `declare_late`, not here.
        node_options: Passed to rclpy's Node (context, cli_args, parameter_overrides, ...).

    """

    def __init__(self, node_name: str, specs: Iterable[ParameterSpec],
                 counters: Iterable[str] = (), late: Iterable[str] = (),
                 **node_options: Any) -> None:
        super().__init__(node_name, **node_options)
        self.diagnostics = Diagnostics(self, node_name, ('parameters', *counters))
        specs = tuple(specs)
        self._specs = {spec.name: spec for spec in specs}
        # Overrides (params files, -p) are read by rclpy before we can look at them.
        self._parameter_overrides = {
            name: coerce_integer(self._specs, parameter)
            for name, parameter in self._parameter_overrides.items()}
        self._late = [spec for spec in specs if spec.name in set(late)]
        self._values = {name: plain_value(value) for name, value in declare_parameters(
            self, [spec for spec in specs if spec not in self._late]).items()}

    def given_values(self) -> dict[str, Any]:
        """Return the values the overrides give (params files, -p), as plain Python.

        What the params-file loader gives dsmc_sim for this node: the configuration built from
        them is the offline tools' (a default the robot decides stays absent).
        """
        return {name: plain_value(parameter.value)
                for name, parameter in self._parameter_overrides.items() if name in self._specs}

    def declare_late(self, defaults: Mapping[str, Any]) -> None:
        """Declare the `late` parameters, with `defaults` for those the overrides do not give.

        A default whose type the spec's descriptor does not take (a list for a double) is left
        at the table's default.
        """
        usable = {}
        for spec in self._late:
            value = defaults.get(spec.name)
            if value is None:
                continue
            if _dynamic(spec) or isinstance(value, (list, tuple)) == isinstance(
                    spec.default, (list, tuple)):
                usable[spec.name] = list(value) if isinstance(value, tuple) else value
        late = {name: plain_value(value)
                for name, value in declare_parameters(self, self._late, usable).items()}
        merged = {**self._values, **late}
        self._values.clear()  # in place, in the table's order, as if declared at once
        self._values.update((name, merged[name]) for name in self._specs if name in merged)
        self._late = []

    def set_parameters(self, parameter_list: list[Parameter]) -> list[SetParametersResult]:
        """Set each parameter; count and log the refused ones."""
        parameter_list = [coerce_integer(self._specs, p) for p in parameter_list]
        try:
            results = super().set_parameters(parameter_list)
        except Exception as error:
            self.diagnostics.reject('parameters', str(error))
            raise
        for parameter, result in zip(parameter_list, results):
            if not result.successful:
                self.diagnostics.reject('parameters', f'{parameter.name}: {result.reason}')
        return results

    def set_parameters_atomically(
        self, parameter_list: list[Parameter],
    ) -> SetParametersResult:
        """Set all or none; count and log a refusal."""
        parameter_list = [coerce_integer(self._specs, p) for p in parameter_list]
        try:
            result = super().set_parameters_atomically(parameter_list)
        except Exception as error:
            self.diagnostics.reject('parameters', str(error))
            raise
        if not result.successful:
            names = ', '.join(p.name for p in parameter_list)
            self.diagnostics.reject('parameters', f'{names}: {result.reason}')
        return result


class Diagnostics:
    """Counts rejections and faults of a node and publishes them on /diagnostics.

    Counters are observable from outside (a DiagnosticArray with one status per node whose
    values are the counters), not only logged. `state` holds further key/value text (timing
    figures, the bound peer, real-time settings).
    """

    OK_LEVEL = DiagnosticStatus.OK
    WARN_LEVEL = DiagnosticStatus.WARN
    ERROR_LEVEL = DiagnosticStatus.ERROR

    LOG_PERIOD = 1.0
    """Shortest wall time between two logged reasons of one counter [s]."""

    def __init__(self, node: Node, name: str, counters: Iterable[str] = (),
                 period: float = 1.0) -> None:
        self.node = node
        self.name = name
        # Every counter is on /diagnostics from the first message on, zeros included.
        self.counts: Counter[str] = Counter(dict.fromkeys(counters, 0))
        self.state: dict[str, str] = {}
        self.level = DiagnosticStatus.OK
        self.message = 'ok'
        self._publisher = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._timer = node.create_timer(period, self.publish)
        self._logged: dict[str, float] = {}
        self.before_publish: Callable[[], None] | None = None
        """Called first by every `publish`: the node sets its level and state there."""
        self.sign: Callable[[DiagnosticArray], None] | None = None
        """Called last, with the array to publish: the node's run key tags it."""

    def reject(self, counter: str, reason: str) -> None:
        """Count a rejected input and log its reason, throttled per counter."""
        self.note(counter, reason, 'rejected ')

    def note(self, counter: str, reason: str, verb: str = '') -> None:
        """Count an event (e.g. a saturated command) and log its reason, throttled per counter."""
        self.counts[counter] += 1
        # Not rclpy's throttle_duration_sec: it throttles per call site, i.e. across every
        # counter, so one kind of rejection would hide the reasons of all others.
        now = time.monotonic()
        if now - self._logged.get(counter, -math.inf) < self.LOG_PERIOD:
            return
        self._logged[counter] = now
        self.node.get_logger().warning(
            f'{verb}({counter}, {self.counts[counter]} so far): {reason}')

    def set_status(self, level: bytes, message: str) -> None:
        """Set the overall level (DiagnosticStatus.OK/WARN/ERROR) and message."""
        self.level = level
        self.message = message

    def publish(self) -> None:
        """Publish the counters now."""
        if self.before_publish is not None:
            self.before_publish()
        values = [KeyValue(key=k, value=str(v)) for k, v in sorted(self.counts.items())]
        values += [KeyValue(key=k, value=v) for k, v in sorted(self.state.items())]
        status = DiagnosticStatus(level=self.level, name=self.name, message=self.message,
                                  hardware_id='dsmc_ros', values=values)
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.node.get_clock().now().to_msg()
        if self.sign is not None:
            self.sign(array)
        self._publisher.publish(array)


class JointMatcher:
    """Find the node's joints, by name, in the `name` array of a JointState message.

    The publisher may order its joints differently and carry extra ones; names must not
    repeat. The last successful match is remembered: a peer sends the same names every time.

    Args:
        joints: The node's joint names, in the order of its math.

    """

    def __init__(self, joints: Sequence[str]) -> None:
        self.joints = tuple(joints)
        self._names: list[str] = []
        self._indices: list[int] = []

    def indices(self, names: Sequence[str]) -> list[int] | str:
        """Return where each joint is in `names`, or the reason why they cannot be found."""
        if names == self._names:
            return self._indices
        if not names:
            return 'has no joint names'
        missing = [joint for joint in self.joints if joint not in names]
        if missing:
            return f'lacks joint(s) {", ".join(missing)} (got {list(names)})'
        if len(set(names)) != len(names):
            return f'repeats a joint name: {list(names)}'
        self._names = list(names)
        self._indices = [self._names.index(joint) for joint in self.joints]
        return self._indices


def stamp_nanoseconds(stamp: Time) -> int:
    """Return builtin_interfaces/Time as integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def sample_of(stamp: Time, sample_time: float, tolerance: float = 1e-3) -> int | None:
    """Return k for a stamp t_k = k Ts, or None if the stamp is off the grid by > tolerance Ts."""
    ratio = stamp_to_seconds(stamp) / sample_time
    sample = round(ratio)
    return sample if abs(ratio - sample) <= tolerance else None
