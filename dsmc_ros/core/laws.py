"""The paper's discrete-time control laws, as plain functions and one stateful controller.

Notation of the paper (all per joint, two joints): e(k) = q(k) - qd(k) [rad], the sliding
surface sigma(k) = e(k) + Lambda e(k-1) of eq. (8) with Lambda = diag(lambda_1, lambda_2),
phi(k) = 1 + ||sigma(k)|| + ||sigma(k)||^2 of eq. (10), Ts the sample time [s].

Laws (selected by the controller parameter `law`):

- ``computed_torque``, eq. (13): tau = u_eq, the nominal-model torque of eq. (14).
- ``dsmc``, eq. (16): tau = u_eq + u_sm, u_sm of eq. (17) with gain eta_sm.
- ``model_free_dsmc``, eq. (28) (the default, simulated in the paper's Section 6): tau = u_eq_hat
  + u_sm, i.e. eq. (17)'s boundary-layer switching law with gain eta_eq + eta_sm and no model.

Decisions (README, "Reading the paper"):

- Eq. (15) is printed as e(k+1) + (1 - Lambda) e(k) + Lambda e(k-1) = 0; substituting (14) into
  (3) gives e(k+1) - (1 - Lambda) e(k) - Lambda e(k-1) = 0, i.e. sigma(k+1) = sigma(k): u_eq
  holds the sliding surface where it is, and u_sm drives it into the boundary layer.
- f1 q(k) + f2 q(k-1) of eq. (4) is evaluated in the algebraically equal form
  M_hat (q(k-1) - 2 q(k)) / Ts^2 + V_hat dq_hat, with dq_hat = (q(k) - q(k-1)) / Ts the backward
  difference, which avoids cancelling two terms of size 1/Ts^2 = 1e8.
- The first sample has no e(k-1): the controller starts from q(k-1) = q(k) - Ts dq(k) (the
  measured velocity extrapolated back one sample) and e(k-1) = q(k-1) - qd(t_k - Ts).
- An optional torque limit clips each joint's torque to [-limit, limit] after the law.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
import enum
import math

from .model import ArmParameters, DynamicsTerms, make_dynamics_terms, make_joint_accelerations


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


def sliding_surface(
    error: Sequence[float], previous_error: Sequence[float], lambdas: Sequence[float],
) -> tuple[float, float]:
    """Eq. (8): sigma(k) = e(k) + Lambda e(k-1) with diagonal Lambda [rad]."""
    return (error[0] + lambdas[0] * previous_error[0],
            error[1] + lambdas[1] * previous_error[1])


def phi(sigma_norm: float) -> float:
    """Return phi of eq. (10): 1 + ||sigma(k)|| + ||sigma(k)||^2 (dimensionless, sigma in rad)."""
    return 1.0 + sigma_norm + sigma_norm * sigma_norm


def switching_torque(
    sigma1: float, sigma2: float, gain: float, epsilon: float,
) -> tuple[float, float]:
    """Boundary-layer switching law of eqs. (17), (27), (28) [N m].

    u = -phi(k) gain sigma / ||sigma|| outside the layer (||sigma|| > epsilon) and
    u = -phi(k) gain sigma / epsilon inside; the two branches agree on ||sigma|| = epsilon, so
    the law is continuous. Eq. (17) uses gain = eta_sm, (27) eta_eq, (28) eta_eq + eta_sm.

    Args:
        sigma1: First component of the sliding surface sigma(k) [rad].
        sigma2: Second component of sigma(k) [rad].
        gain: eta [N m], >= 0.
        epsilon: Boundary-layer width [rad], > 0.

    """
    norm = math.sqrt(sigma1 * sigma1 + sigma2 * sigma2)
    scale = -phi(norm) * gain / (norm if norm > epsilon else epsilon)
    return scale * sigma1, scale * sigma2


def equivalent_control(
    q: Sequence[float], previous_q: Sequence[float], error: Sequence[float],
    previous_error: Sequence[float], next_reference: Sequence[float], lambdas: Sequence[float],
    nominal_terms: DynamicsTerms, sample_time: float,
) -> tuple[float, float]:
    """Eq. (14): the nominal-model (computed) torque u_eq(k) [N m].

    u_eq = M_hat/Ts^2 (qd(k+1) + (1 - Lambda) e(k) + Lambda e(k-1)) + f1_hat q(k)
           + f2_hat q(k-1) + G_hat(q(k)),

    with f1_hat, f2_hat of eq. (4) built from the nominal model and the backward-difference
    velocity (see the module docstring for the equivalent form used).

    Args:
        q: q(k) [rad].
        previous_q: q(k-1) [rad].
        error: e(k) [rad].
        previous_error: e(k-1) [rad].
        next_reference: qd(k+1) [rad].
        lambdas: Diagonal of Lambda.
        nominal_terms: make_dynamics_terms(nominal model): M_hat, V_hat, G_hat.
        sample_time: Ts [s].

    """
    velocity1 = (q[0] - previous_q[0]) / sample_time
    velocity2 = (q[1] - previous_q[1]) / sample_time
    m11, m12, m22, n1, n2 = nominal_terms(q[0], q[1], velocity1, velocity2)
    inverse_ts2 = 1.0 / (sample_time * sample_time)
    target1 = (next_reference[0] + (1.0 - lambdas[0]) * error[0]
               + lambdas[0] * previous_error[0] - 2.0 * q[0] + previous_q[0]) * inverse_ts2
    target2 = (next_reference[1] + (1.0 - lambdas[1]) * error[1]
               + lambdas[1] * previous_error[1] - 2.0 * q[1] + previous_q[1]) * inverse_ts2
    return m11 * target1 + m12 * target2 + n1, m12 * target1 + m22 * target2 + n2


def characteristic_model_step(
    q: Sequence[float], previous_q: Sequence[float], tau: Sequence[float],
    params: ArmParameters, sample_time: float,
) -> tuple[float, float]:
    """Eq. (5): q(k+1) of the discrete characteristic model (3) of the arm [rad].

    q(k+1) = q(k) + (q(k) - q(k-1)) + Ts^2 M^-1 (tau - V dq_hat - G), which is eq. (5) with
    Gamma(k) = Ts^2 M^-1(q(k)) of eq. (6) and f1, f2 of eq. (4). Used to check eq. (15).
    """
    velocity1 = (q[0] - previous_q[0]) / sample_time
    velocity2 = (q[1] - previous_q[1]) / sample_time
    ddq1, ddq2 = make_joint_accelerations(params)(
        q[0], q[1], velocity1, velocity2, tau[0], tau[1])
    ts2 = sample_time * sample_time
    return (q[0] + (q[0] - previous_q[0]) + ts2 * ddq1,
            q[1] + (q[1] - previous_q[1]) + ts2 * ddq2)


def _check_finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f'{name} must be finite, got {value!r}')
    return value


@dataclass(frozen=True, slots=True)
class ControllerGains:
    """Gains of the discrete sliding mode controller.

    Attributes:
        law: Which law computes tau(k).
        eta_eq: eta_eq of eq. (27) [N m], >= 0; (28) uses eta_eq + eta_sm.
        eta_sm: eta_sm of eq. (17) [N m], >= 0.
        switching_gain: eta_eq + eta_sm, the gain of eq. (28) (derived).
        epsilon: Boundary-layer width of eqs. (17), (27), (28) [rad], > 0.
        lambdas: Diagonal of Lambda of eq. (8), one per joint, each |lambda| < 1.
        torque_limit: Per-joint torque limit [N m], > 0, or math.inf for none.

    """

    law: Law = Law.MODEL_FREE_DSMC
    eta_eq: float = 27.5
    eta_sm: float = 27.5
    epsilon: float = 0.03
    lambdas: tuple[float, float] = (-0.4, -0.4)
    torque_limit: float = math.inf
    switching_gain: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.law, Law):
            object.__setattr__(self, 'law', Law(self.law))
        for name in ('eta_eq', 'eta_sm'):
            if not _check_finite(name, getattr(self, name)) >= 0.0:
                raise ValueError(f'{name} must be >= 0, got {getattr(self, name)!r}')
        if not _check_finite('epsilon', self.epsilon) > 0.0:
            raise ValueError(f'epsilon must be > 0, got {self.epsilon!r}')
        lambdas = tuple(_check_finite('lambda', v) for v in self.lambdas)
        if len(lambdas) != 2 or not all(abs(v) < 1.0 for v in lambdas):
            raise ValueError(f'lambda needs 2 values with |lambda| < 1, got {lambdas!r}')
        object.__setattr__(self, 'lambdas', lambdas)
        if math.isnan(self.torque_limit) or not self.torque_limit > 0.0:
            raise ValueError(f'torque_limit must be > 0, got {self.torque_limit!r}')
        # eq. (28) = (27) + (17): one switching law with gain eta_eq + eta_sm
        object.__setattr__(self, 'switching_gain', float(self.eta_eq) + float(self.eta_sm))

    def updated(self, **changes: object) -> ControllerGains:
        """Return validated gains with some fields changed (raises ValueError if invalid)."""
        return replace(self, **changes)


class DiscreteSlidingModeController:
    """Discrete-time controller of the paper: one call of `update` per sample.

    Its explicit state is q(k-1) and e(k-1) (`previous_q`, `previous_error`, [rad]), None
    before `start`. `gains` is read every sample: assign new ControllerGains to retune live.

    Args:
        gains: Initial gains.
        nominal: Nominal model M_hat, f_hat, G_hat of laws (13) and (16).
        sample_time: Ts [s].

    """

    __slots__ = ('gains', 'nominal', 'sample_time', 'previous_q', 'previous_error',
                 '_nominal_terms')

    def __init__(
        self, gains: ControllerGains, nominal: ArmParameters, sample_time: float,
    ) -> None:
        if not (math.isfinite(sample_time) and sample_time > 0.0):
            raise ValueError(f'sample_time must be finite and > 0, got {sample_time!r}')
        self.gains = gains
        self.sample_time = float(sample_time)
        self.previous_q: tuple[float, float] | None = None
        self.previous_error: tuple[float, float] | None = None
        self.set_nominal(nominal)

    def set_nominal(self, nominal: ArmParameters) -> None:
        """Replace the nominal model (used from the next sample on)."""
        self.nominal = nominal
        self._nominal_terms = make_dynamics_terms(nominal)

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
        previous_q = (q[0] - self.sample_time * dq[0], q[1] - self.sample_time * dq[1])
        self.previous_q = previous_q
        self.previous_error = (previous_q[0] - previous_reference[0],
                               previous_q[1] - previous_reference[1])

    def update(
        self, q1: float, q2: float, qd1: float, qd2: float, next_qd1: float, next_qd2: float,
    ) -> tuple[float, float, float, float]:
        """Compute tau(k) for the measured q(k) and advance the state.

        Args:
            q1, q2: q(k) [rad].
            qd1, qd2: qd(k) [rad].
            next_qd1, next_qd2: qd(k+1) [rad] (used by u_eq of laws (13), (16)).

        Returns:
            (tau1, tau2, sigma1, sigma2): torque [N m] to hold over [t_k, t_k+1) and the
            sliding surface sigma(k) [rad].

        Raises:
            RuntimeError: If `start` was not called.

        """
        previous_error = self.previous_error
        previous_q = self.previous_q
        if previous_error is None or previous_q is None:
            raise RuntimeError('start() must be called before the first update()')
        gains = self.gains
        error = (q1 - qd1, q2 - qd2)
        sigma1, sigma2 = sliding_surface(error, previous_error, gains.lambdas)
        law = gains.law
        if law is _MODEL_FREE_DSMC:
            tau1, tau2 = switching_torque(sigma1, sigma2, gains.switching_gain, gains.epsilon)
        else:
            tau1, tau2 = equivalent_control(
                (q1, q2), previous_q, error, previous_error, (next_qd1, next_qd2),
                gains.lambdas, self._nominal_terms, self.sample_time)
            if law is Law.DSMC:
                sliding1, sliding2 = switching_torque(sigma1, sigma2, gains.eta_sm,
                                                      gains.epsilon)
                tau1 += sliding1
                tau2 += sliding2
        self.previous_q = (q1, q2)
        self.previous_error = error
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
