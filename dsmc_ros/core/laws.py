"""The paper's discrete-time control laws for n joints, as plain functions and one controller.

Notation of the paper: e(k) = q(k) - qd(k) [rad], the sliding surface sigma(k) = e(k) + Lambda
e(k-1) of eq. (8) with Lambda = diag(lambda_1, .., lambda_n), phi(k) = 1 + ||sigma(k)|| +
||sigma(k)||^2 of eq. (10) (the norm over all joints, as printed), Ts the sample time [s].

Laws (selected by the controller parameter `law`):

- ``computed_torque``, eq. (13): tau = u_eq, the nominal-model torque of eq. (14).
- ``dsmc``, eq. (16): tau = u_eq + u_sm, u_sm of eq. (17) with gain eta_sm.
- ``model_free_dsmc``, eq. (28) (the default, simulated in the paper's Section 6): tau = u_eq_hat
  + u_sm, i.e. eq. (17)'s boundary-layer switching law with gain eta_eq + eta_sm and no model.

Per-joint gains (docs/paper-decisions.md): eta_eq, eta_sm and epsilon may each be one value
for all joints (the paper's case) or one per joint. Joint i then gets

    u_i = -phi(k) eta_i sigma_i / max(||sigma(k)||, epsilon_i),

i.e. eta = diag(eta_i) multiplies the paper's vector law, and joint i's boundary layer is
||sigma|| <= epsilon_i: continuous in sigma, the paper's law when all are equal, and in the layer
a stiffness phi eta_i / epsilon_i per joint.

Decisions (docs/paper-decisions.md):

- Eq. (15) is printed as e(k+1) + (1 - Lambda) e(k) + Lambda e(k-1) = 0; substituting (14) into
  (3) gives e(k+1) - (1 - Lambda) e(k) - Lambda e(k-1) = 0, i.e. sigma(k+1) = sigma(k): u_eq
  holds the sliding surface where it is, and u_sm drives it into the boundary layer.
- f1 q(k) + f2 q(k-1) of eq. (4) is evaluated in the algebraically equal form
  M_hat (q(k-1) - 2 q(k)) / Ts^2 + V_hat dq_hat, with dq_hat = (q(k) - q(k-1)) / Ts the backward
  difference, which avoids cancelling two terms of size 1/Ts^2 = 1e8; so u_eq = M_hat a +
  n_hat(q, dq_hat) with a = (qd(k+1) + (1 - Lambda) e(k) + Lambda e(k-1) - 2 q(k) + q(k-1)) /
  Ts^2, one inverse-dynamics call of the nominal model.
- The first sample has no e(k-1): the controller starts from q(k-1) = q(k) - Ts dq(k) (the
  measured velocity extrapolated back one sample) and e(k-1) = q(k-1) - qd(t_k - Ts).
- An optional torque limit (one for all joints, or one per joint) clips each joint's torque to
  [-limit, limit] after the law.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
import enum
import math
from typing import NamedTuple

from .robot_model import as_robot_model, InverseDynamics, RobotModel
from .two_link_arm import ArmParameters

Gain = float | tuple[float, ...]
"""One value for all joints, or one per joint."""


class Law(enum.Enum):
    """Control laws of the paper, by their parameter value."""

    COMPUTED_TORQUE = 'computed_torque'
    DSMC = 'dsmc'
    MODEL_FREE_DSMC = 'model_free_dsmc'

    @property
    def equation(self) -> str:
        """The paper's equation number of this law."""
        return {'computed_torque': '(13)', 'dsmc': '(16)', 'model_free_dsmc': '(28)'}[self.value]


LAW_NAMES = tuple(law.value for law in Law)
# Loading a module global is faster than looking up an enum member (0.03 s per paper run).
_MODEL_FREE_DSMC = Law.MODEL_FREE_DSMC
_DSMC = Law.DSMC


def sliding_surface(
    error: Sequence[float], previous_error: Sequence[float], lambdas: Sequence[float],
) -> tuple[float, ...]:
    """Eq. (8): sigma(k) = e(k) + Lambda e(k-1) with diagonal Lambda [rad]."""
    return tuple([e + lam * p for e, lam, p in zip(error, lambdas, previous_error)])


def phi(sigma_norm: float) -> float:
    """Return phi of eq. (10): 1 + ||sigma(k)|| + ||sigma(k)||^2 (dimensionless, sigma in rad)."""
    return 1.0 + sigma_norm + sigma_norm * sigma_norm


def switching_torque(sigma: Sequence[float], gain: Sequence[float],
                     epsilon: Sequence[float]) -> tuple[float, ...]:
    """Boundary-layer switching law of eqs. (17), (27), (28), per joint [N m].

    u_i = -phi(k) gain_i sigma_i / max(||sigma||, epsilon_i): -phi gain sigma / ||sigma||
    outside the layer, -phi gain sigma / epsilon inside; the branches agree on the edge, so the
    law is continuous. Eq. (17) uses gain = eta_sm, (27) eta_eq, (28) eta_eq + eta_sm.

    Args:
        sigma: The sliding surface sigma(k) [rad], one value per joint.
        gain: eta per joint [N m], >= 0.
        epsilon: Boundary-layer width per joint [rad], > 0.

    """
    return tuple(_switching(sigma, gain, epsilon))


def _switching(sigma: Sequence[float], gain: Sequence[float],
               epsilon: Sequence[float]) -> list[float]:
    """`switching_torque` as a list (the controller's hot path)."""
    norm = math.sqrt(sum([s * s for s in sigma]))
    weight = -(1.0 + norm + norm * norm)  # -phi(k), eq. (10)
    return [weight * g / (norm if norm > e else e) * s for s, g, e in zip(sigma, gain, epsilon)]


def _switching_torque_pair(
    sigma1: float, sigma2: float, gain: float, epsilon: float,
) -> tuple[float, float]:
    """`switching_torque` for two joints and one gain and epsilon (the paper's hot path)."""
    norm = math.sqrt(sigma1 * sigma1 + sigma2 * sigma2)
    scale = -phi(norm) * gain / (norm if norm > epsilon else epsilon)
    return scale * sigma1, scale * sigma2


def equivalent_control(
    q: Sequence[float], previous_q: Sequence[float], error: Sequence[float],
    previous_error: Sequence[float], next_reference: Sequence[float], lambdas: Sequence[float],
    inverse_dynamics: InverseDynamics, sample_time: float,
) -> tuple[float, ...]:
    """Eq. (14): the nominal-model (computed) torque u_eq(k) [N m], for n joints.

    u_eq = M_hat/Ts^2 (qd(k+1) + (1 - Lambda) e(k) + Lambda e(k-1)) + f1_hat q(k)
           + f2_hat q(k-1) + G_hat(q(k)),

    with f1_hat, f2_hat of eq. (4) from the nominal model and the backward-difference velocity,
    evaluated as M_hat a + n_hat (module docstring): one inverse-dynamics call.

    Args:
        q: q(k) [rad].
        previous_q: q(k-1) [rad].
        error: e(k) [rad].
        previous_error: e(k-1) [rad].
        next_reference: qd(k+1) [rad].
        lambdas: Diagonal of Lambda.
        inverse_dynamics: The nominal model's `make_inverse_dynamics()`.
        sample_time: Ts [s].

    """
    inverse_ts2 = 1.0 / (sample_time * sample_time)
    return inverse_dynamics(
        *q, *[(a - b) / sample_time for a, b in zip(q, previous_q)],
        *[(r + (1.0 - lam) * e + lam * p - 2.0 * x + b) * inverse_ts2
          for r, lam, e, p, x, b in zip(next_reference, lambdas, error, previous_error, q,
                                        previous_q)])


def _equivalent_control_pair(
    q1: float, q2: float, previous_q: tuple[float, float], error1: float, error2: float,
    previous_error: tuple[float, float], next_qd1: float, next_qd2: float,
    lambdas: tuple[float, float], inverse_dynamics: InverseDynamics, sample_time: float,
) -> tuple[float, ...]:
    """`equivalent_control` for two joints, unrolled (the same operations)."""
    velocity1 = (q1 - previous_q[0]) / sample_time
    velocity2 = (q2 - previous_q[1]) / sample_time
    inverse_ts2 = 1.0 / (sample_time * sample_time)
    lambda1, lambda2 = lambdas
    target1 = (next_qd1 + (1.0 - lambda1) * error1 + lambda1 * previous_error[0] - 2.0 * q1
               + previous_q[0]) * inverse_ts2
    target2 = (next_qd2 + (1.0 - lambda2) * error2 + lambda2 * previous_error[1] - 2.0 * q2
               + previous_q[1]) * inverse_ts2
    return inverse_dynamics(q1, q2, velocity1, velocity2, target1, target2)


def characteristic_model_step(
    q: Sequence[float], previous_q: Sequence[float], tau: Sequence[float],
    model: RobotModel | ArmParameters, sample_time: float,
) -> tuple[float, ...]:
    """Eq. (5): q(k+1) of the discrete characteristic model (3) of the arm [rad].

    q(k+1) = q(k) + (q(k) - q(k-1)) + Ts^2 M^-1 (tau - V dq_hat - G), which is eq. (5) with
    Gamma(k) = Ts^2 M^-1(q(k)) of eq. (6) and f1, f2 of eq. (4). Used to check eq. (15).
    """
    velocity = [(a - b) / sample_time for a, b in zip(q, previous_q)]
    ddq = as_robot_model(model).forward_dynamics(q, velocity, tau)
    ts2 = sample_time * sample_time
    return tuple(a + (a - b) + ts2 * float(c) for a, b, c in zip(q, previous_q, ddq))


def _check_finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f'{name} must be finite, got {value!r}')
    return value


def _gain(name: str, value: Gain, low: float, inclusive: bool) -> Gain:
    """Check a scalar or per-joint gain against its lower bound; keep its form."""
    values = (value,) if isinstance(value, (int, float)) else tuple(value)
    checked = tuple(_check_finite(name, v) for v in values)
    if not checked:
        raise ValueError(f'{name} needs at least one value')
    if not all(v >= low if inclusive else v > low for v in checked):
        raise ValueError(f'{name} must be {">=" if inclusive else ">"} {low:g}, got {value!r}')
    return checked[0] if isinstance(value, (int, float)) else checked


class JointGains(NamedTuple):
    """ControllerGains expanded to n joints: one tuple of n values each."""

    lambdas: tuple[float, ...]
    switching_gain: tuple[float, ...]
    """eta_eq + eta_sm per joint (eq. (28))."""
    eta_sm: tuple[float, ...]
    epsilon: tuple[float, ...]
    torque_limit: tuple[float, ...]


def _per_joint(value: Gain, count: int, name: str) -> tuple[float, ...]:
    if isinstance(value, float):
        return (value,) * count
    if len(value) != count:
        raise ValueError(f'{name} needs {count} values (one per joint), got {len(value)}')
    return value


@dataclass(frozen=True, slots=True)
class ControllerGains:
    """Gains of the discrete sliding mode controller.

    eta_eq, eta_sm, epsilon, lambdas and torque_limit each take one value for all joints or a
    tuple of one value per joint (module docstring); the tuples of one set agree in length.

    Attributes:
        law: Which law computes tau(k).
        eta_eq: eta_eq of eq. (27) [N m], >= 0; (28) uses eta_eq + eta_sm.
        eta_sm: eta_sm of eq. (17) [N m], >= 0.
        switching_gain: eta_eq + eta_sm, the gain of eq. (28) (derived; per joint if either is).
        epsilon: Boundary-layer width of eqs. (17), (27), (28) [rad], > 0.
        lambdas: Diagonal of Lambda of eq. (8), |lambda| < 1.
        torque_limit: Torque limit [N m], > 0, or math.inf for none.

    """

    law: Law = Law.MODEL_FREE_DSMC
    eta_eq: Gain = 27.5
    eta_sm: Gain = 27.5
    epsilon: Gain = 0.03
    lambdas: Gain = (-0.4, -0.4)
    torque_limit: Gain = math.inf
    switching_gain: Gain = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.law, Law):
            object.__setattr__(self, 'law', Law(self.law))
        for name in ('eta_eq', 'eta_sm'):
            object.__setattr__(self, name, _gain(name, getattr(self, name), 0.0, True))
        object.__setattr__(self, 'epsilon', _gain('epsilon', self.epsilon, 0.0, False))
        lambdas = _gain('lambda', self.lambdas, -1.0, False)
        if not all(abs(v) < 1.0 for v in ((lambdas,) if isinstance(lambdas, float)
                                          else lambdas)):
            raise ValueError(f'lambda needs |lambda| < 1, got {self.lambdas!r}')
        object.__setattr__(self, 'lambdas', lambdas)
        limit = self.torque_limit
        limits = (limit,) if isinstance(limit, (int, float)) else tuple(limit)
        if not limits or any(math.isnan(v) or not v > 0.0 for v in limits):
            raise ValueError(f'torque_limit must be > 0, got {self.torque_limit!r}')
        object.__setattr__(self, 'torque_limit', float(limit) if isinstance(limit, (int, float))
                           else tuple(float(v) for v in limits))
        lengths = {len(v) for v in (self.eta_eq, self.eta_sm, self.epsilon, self.lambdas,
                                    self.torque_limit) if isinstance(v, tuple)}
        if len(lengths) > 1:
            raise ValueError('per-joint gains need the same number of values, got '
                             f'{sorted(lengths)}')
        # eq. (28) = (27) + (17): one switching law with gain eta_eq + eta_sm
        if isinstance(self.eta_eq, float) and isinstance(self.eta_sm, float):
            switching: Gain = self.eta_eq + self.eta_sm
        else:
            count = lengths.pop()
            switching = tuple(a + b for a, b in zip(_per_joint(self.eta_eq, count, 'eta_eq'),
                                                    _per_joint(self.eta_sm, count, 'eta_sm')))
        object.__setattr__(self, 'switching_gain', switching)

    @property
    def joint_count(self) -> int | None:
        """The length of the per-joint values, or None if every value is one for all joints."""
        for value in (self.lambdas, self.eta_eq, self.eta_sm, self.epsilon, self.torque_limit):
            if isinstance(value, tuple):
                return len(value)
        return None

    def per_joint(self, count: int) -> JointGains:
        """Return the gains expanded to `count` joints (ValueError if a length differs)."""
        return JointGains(
            _per_joint(self.lambdas, count, 'lambda'),
            _per_joint(self.switching_gain, count, 'eta_eq + eta_sm'),
            _per_joint(self.eta_sm, count, 'eta_sm'),
            _per_joint(self.epsilon, count, 'epsilon'),
            _per_joint(self.torque_limit, count, 'torque_limit'))

    @property
    def layer_width(self) -> float:
        """Epsilon, or the smallest per-joint epsilon: inside it every joint is in its layer."""
        return self.epsilon if isinstance(self.epsilon, float) else min(self.epsilon)

    @property
    def is_pair(self) -> bool:
        """True for the paper's form: two lambdas, every other value one for both joints."""
        return (isinstance(self.lambdas, tuple) and len(self.lambdas) == 2
                and isinstance(self.switching_gain, float) and isinstance(self.epsilon, float)
                and isinstance(self.torque_limit, float))

    def updated(self, **changes: object) -> ControllerGains:
        """Return validated gains with some fields changed (raises ValueError if invalid)."""
        return replace(self, **changes)


class DiscreteSlidingModeController:
    """Discrete-time controller of the paper for n joints: one call of `update` per sample.

    update(*q, *qd, *next_qd) -> (*tau, *sigma): q(k), qd(k), qd(k+1) [rad] in, the torque to
    hold over [t_k, t_k+1) [N m] and sigma(k) [rad] out; for two joints
    update(q1, q2, qd1, qd2, next_qd1, next_qd2) -> (tau1, tau2, sigma1, sigma2). Raises
    RuntimeError before `start`. `update` is bound to the paper's unrolled two-joint form
    when the gains allow it (`ControllerGains.is_pair`), else to the n-joint form; both give
    the same numbers. Look it up again after assigning new gains.

    Its explicit state is q(k-1) and e(k-1) (`previous_q`, `previous_error`, [rad]), None
    before `start`. `gains` is read every sample: assign new ControllerGains to retune live
    (checked against the joint count; ValueError leaves the old gains).

    Args:
        gains: Initial gains.
        nominal: Nominal model M_hat, n_hat of laws (13) and (16) (ArmParameters: the closed
            form of eq. (29)); its joint count is the controller's.
        sample_time: Ts [s].

    """

    __slots__ = ('_gains', '_joint_gains', 'nominal', 'joint_count', 'sample_time',
                 'previous_q', 'previous_error', '_inverse_dynamics', 'update')

    def __init__(self, gains: ControllerGains, nominal: RobotModel | ArmParameters,
                 sample_time: float) -> None:
        if not (math.isfinite(sample_time) and sample_time > 0.0):
            raise ValueError(f'sample_time must be finite and > 0, got {sample_time!r}')
        self.sample_time = float(sample_time)
        self.previous_q: tuple[float, ...] | None = None
        self.previous_error: tuple[float, ...] | None = None
        model = as_robot_model(nominal)
        self.joint_count = model.joint_count
        self.set_nominal(nominal)
        self.gains = gains

    @property
    def gains(self) -> ControllerGains:
        """The gains in use."""
        return self._gains

    @gains.setter
    def gains(self, gains: ControllerGains) -> None:
        joint_gains = gains.per_joint(self.joint_count)
        self._gains = gains
        self._joint_gains = joint_gains
        self.update = (self._update_pair if self.joint_count == 2 and gains.is_pair
                       else self._update_joints)

    def set_nominal(self, nominal: RobotModel | ArmParameters) -> None:
        """Replace the nominal model (used from the next sample on; same joint count)."""
        model = as_robot_model(nominal)
        if model.joint_count != self.joint_count:
            raise ValueError(f'the nominal model has {model.joint_count} joints, the controller '
                             f'{self.joint_count}')
        self.nominal = nominal
        self._inverse_dynamics = model.make_inverse_dynamics()

    @property
    def started(self) -> bool:
        """True once `start` has set q(k-1) and e(k-1)."""
        return self.previous_error is not None

    def start(
        self, q: Sequence[float], dq: Sequence[float], previous_reference: Sequence[float],
    ) -> None:
        """Initialise q(k-1) and e(k-1) before the first sample (or after a restart).

        Args:
            q: Measured q(k) [rad].
            dq: Measured dq(k) [rad/s]; q(k-1) = q(k) - Ts dq(k).
            previous_reference: qd(k-1) [rad].

        """
        if not len(q) == len(dq) == len(previous_reference) == self.joint_count:
            raise ValueError(f'start needs {self.joint_count} values each of q, dq and qd(k-1)')
        previous_q = tuple(a - self.sample_time * b for a, b in zip(q, dq))
        self.previous_q = previous_q
        self.previous_error = tuple(a - b for a, b in zip(previous_q, previous_reference))

    def _update_pair(
        self, q1: float, q2: float, qd1: float, qd2: float, next_qd1: float, next_qd2: float,
    ) -> tuple[float, float, float, float]:
        """Compute the two-joint law with one gain, epsilon, limit (the paper's hot path)."""
        previous_error = self.previous_error
        previous_q = self.previous_q
        if previous_error is None or previous_q is None:
            raise RuntimeError('start() must be called before the first update()')
        gains = self._gains
        error1 = q1 - qd1
        error2 = q2 - qd2
        lambda1, lambda2 = gains.lambdas
        sigma1 = error1 + lambda1 * previous_error[0]
        sigma2 = error2 + lambda2 * previous_error[1]
        law = gains.law
        if law is _MODEL_FREE_DSMC:
            tau1, tau2 = _switching_torque_pair(sigma1, sigma2, gains.switching_gain,
                                                gains.epsilon)
        else:
            tau1, tau2 = _equivalent_control_pair(
                q1, q2, previous_q, error1, error2, previous_error, next_qd1, next_qd2,
                gains.lambdas, self._inverse_dynamics, self.sample_time)
            if law is _DSMC:
                sliding1, sliding2 = _switching_torque_pair(sigma1, sigma2, gains.eta_sm,
                                                            gains.epsilon)
                tau1 += sliding1
                tau2 += sliding2
        self.previous_q = (q1, q2)
        self.previous_error = (error1, error2)
        # Saturate; a NaN compares false both ways and stays NaN, for the caller to reject.
        limit = gains.torque_limit
        if tau1 > limit:
            tau1 = limit
        elif tau1 < -limit:
            tau1 = -limit
        if tau2 > limit:
            tau2 = limit
        elif tau2 < -limit:
            tau2 = -limit
        return tau1, tau2, sigma1, sigma2

    def _update_joints(self, *values: float) -> tuple[float, ...]:
        """Compute the n-joint law; values are q(k), qd(k), qd(k+1), n each."""
        previous_error = self.previous_error
        previous_q = self.previous_q
        if previous_error is None or previous_q is None:
            raise RuntimeError('start() must be called before the first update()')
        n = self.joint_count
        if len(values) != 3 * n:
            raise ValueError(f'update needs {3 * n} values (q, qd, qd(k+1)), got {len(values)}')
        gains = self._joint_gains
        q = values[:n]
        error = tuple([a - b for a, b in zip(q, values[n:n + n])])
        sigma = [e + lam * p for e, lam, p in zip(error, gains.lambdas, previous_error)]
        law = self._gains.law
        if law is _MODEL_FREE_DSMC:
            tau = _switching(sigma, gains.switching_gain, gains.epsilon)
        else:
            tau = equivalent_control(q, previous_q, error, previous_error, values[n + n:],
                                     gains.lambdas, self._inverse_dynamics, self.sample_time)
            if law is _DSMC:
                tau = [a + b for a, b in zip(tau, _switching(sigma, gains.eta_sm,
                                                             gains.epsilon))]
        self.previous_q = q
        self.previous_error = error
        # Saturate per joint; a NaN compares false both ways and stays NaN.
        return (*[limit if t > limit else -limit if t < -limit else t
                  for t, limit in zip(tau, gains.torque_limit)], *sigma)
