"""N URDF arms of one structure as one `BatchDynamics`: the batch simulator for any arm.

`PinocchioModel.stack` returns a `UrdfBatchDynamics`: the arms' shared structure (a
`rbd_chain.RigidBodyChain`, read from pinocchio's model) and each scenario's body inertias
(its payloads and link masses, from its own pinocchio model), with the batch rigid-body
algorithms over them, every quantity an array over the scenarios in the models' joint order:
(n, N), M (n, n, N). The models are `PinocchioModel`s, so a URDF is parsed and checked in one
place (`urdf`, `pinocchio_model`) and a mass change means what `with_mass_change` makes of it.

Two kernels compute the same algorithms: the NumPy reference (`batch_rbd`) and, where numba
can be imported, compiled ones (`batch_rbd_compiled`), held equal to it by
test/unit/test_batch_rbd.py; the compiled ones are the default, the NumPy ones the fallback
(docs/studies.md has their speeds).

The plant step (`UrdfBatchStep`) is the scalar step of `PinocchioModel.make_plant_step` over
N scenarios: classical RK4 with the torque held, stage points x + (h/2) k1, x + (h/2) k2,
x + h k3, one forward-dynamics (ABA) call per stage, the state advanced in place by the
weighted slopes; `set_dynamics` switches scenarios' models at a payload change.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
import os

import numpy as np
from numpy.typing import NDArray

from . import batch_rbd
from .integrator import rk4_tableau
from .rbd_chain import body_inertias, chain_from_pinocchio, RigidBodyChain
from .robot_model import (
    BatchDynamics, FloatArray, load_urdf_model, MassChange, RobotModel, RobotModelError)

KERNELS_VARIABLE = 'DSMC_BATCH_KERNELS'
"""Environment variable: 'numpy' makes the NumPy kernels the default even with numba."""


def compiled_kernels_available() -> bool:
    """Return True if the compiled kernels can be used (numba imports)."""
    from . import batch_rbd_compiled
    return batch_rbd_compiled.AVAILABLE


def _default_compiled() -> bool:
    if os.environ.get(KERNELS_VARIABLE, '').strip().lower() == 'numpy':
        return False
    return compiled_kernels_available()


class UrdfBatchDynamics:
    """N URDF arms of one structure, each with its own body inertias (module docstring).

    Args:
        chain: The structure the arms share.
        inertias: Body inertias per scenario (`rbd_chain.body_inertias`), shape (N, n, 10).
        order: For each of the models' joints, its index in the chain, shape (n,).
        compiled: Use the compiled kernels (None: if numba imports, unless
            DSMC_BATCH_KERNELS=numpy).

    """

    def __init__(self, chain: RigidBodyChain, inertias: FloatArray, order: Sequence[int],
                 compiled: bool | None = None) -> None:
        self.chain = chain
        self.inertias = np.ascontiguousarray(inertias, dtype=np.float64)
        self.order = np.array(order, dtype=np.int64)
        n = chain.joint_count
        if self.inertias.ndim != 3 or self.inertias.shape[1:] != (n, 10):
            raise ValueError(f'inertias must have shape (N, {n}, 10), got {self.inertias.shape}')
        if sorted(self.order.tolist()) != list(range(n)):
            raise ValueError(f'order must be a permutation of 0..{n - 1}, got {self.order}')
        self.compiled = _default_compiled() if compiled is None else bool(compiled)
        if self.compiled and not compiled_kernels_available():
            raise RobotModelError('the compiled batch kernels need numba, which cannot be '
                                  'imported: pip install numba (requirements.txt)')

    @property
    def joint_count(self) -> int:
        """n."""
        return self.chain.joint_count

    @property
    def count(self) -> int:
        """N."""
        return self.inertias.shape[0]

    # -- between the models' order, rows (n, N), and the chain's, (N, n) ----------------------

    def _chain_rows(self, values: FloatArray, name: str) -> FloatArray:
        array = np.asarray(values, dtype=np.float64)
        if array.shape != (self.joint_count, self.count):
            raise ValueError(f'{name} must have shape ({self.joint_count}, {self.count}), got '
                             f'{array.shape}')
        result = np.empty((self.count, self.joint_count))
        result[:, self.order] = array.T
        return result

    def _model_rows(self, values: FloatArray) -> FloatArray:
        return np.ascontiguousarray(values[:, self.order].T)

    def _kernels(self):  # noqa: ANN202 (a module)
        from . import batch_rbd_compiled
        return batch_rbd_compiled

    # -- the dynamics -----------------------------------------------------------------------

    def forward_dynamics(self, q: FloatArray, dq: FloatArray, tau: FloatArray) -> FloatArray:
        """Ddq = M(q)^-1 (tau - n(q, dq)) per scenario (ABA), shape (n, N)."""
        if self.compiled:
            return self._kernels().forward_dynamics(self, q, dq, tau)
        return self._model_rows(batch_rbd.forward_dynamics(
            self.chain, self.inertias, self._chain_rows(q, 'q'), self._chain_rows(dq, 'dq'),
            self._chain_rows(tau, 'tau')))

    def inverse_dynamics(self, q: FloatArray, dq: FloatArray, ddq: FloatArray) -> FloatArray:
        """Tau = M(q) ddq + n(q, dq) per scenario (RNEA), shape (n, N)."""
        if self.compiled:
            return self._kernels().inverse_dynamics(self, q, dq, ddq)
        return self._model_rows(batch_rbd.inverse_dynamics(
            self.chain, self.inertias, self._chain_rows(q, 'q'), self._chain_rows(dq, 'dq'),
            self._chain_rows(ddq, 'ddq')))

    def bias_forces(self, q: FloatArray, dq: FloatArray) -> FloatArray:
        """n(q, dq) = V(q, dq) dq + G(q) of eq. (1) per scenario (RNEA, ddq = 0), (n, N)."""
        return self.inverse_dynamics(q, dq, np.zeros((self.joint_count, self.count)))

    def mass_matrix(self, q: FloatArray) -> FloatArray:
        """M(q) per scenario (CRBA), shape (n, n, N)."""
        if self.compiled:
            return self._kernels().mass_matrix(self, q)
        mass = batch_rbd.mass_matrix(self.chain, self.inertias, self._chain_rows(q, 'q'))
        return np.ascontiguousarray(mass[:, self.order][:, :, self.order].transpose(1, 2, 0))

    def where(self, mask: NDArray[np.bool_], other: BatchDynamics) -> UrdfBatchDynamics:
        """Return the arms of `other` for the scenarios whose mask is true, these for the rest."""
        if not (isinstance(other, UrdfBatchDynamics) and other.chain.same_structure(self.chain)
                and np.array_equal(other.order, self.order) and other.count == self.count):
            raise RobotModelError('a URDF batch can only take arms of its own structure and '
                                  'count')
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (self.count,):
            raise ValueError(f'mask must have shape ({self.count},), got {mask.shape}')
        inertias = np.where(mask[:, np.newaxis, np.newaxis], other.inertias, self.inertias)
        return UrdfBatchDynamics(self.chain, inertias, self.order, self.compiled)

    def make_plant_step(self, sample_time: float, substeps: int = 1) -> UrdfBatchStep:
        """Return the in-place batch RK4 step (torque held) over these arms."""
        return UrdfBatchStep(self, sample_time, substeps)


class UrdfBatchStep:
    """`PinocchioModel.make_plant_step` over N scenarios, in place on the state (2n, N).

    Args:
        dynamics: The arms, one per scenario.
        sample_time: Ts [s], > 0.
        substeps: RK4 steps per sample, >= 1.

    """

    def __init__(self, dynamics: UrdfBatchDynamics, sample_time: float,
                 substeps: int = 1) -> None:
        self._tableau = rk4_tableau(sample_time, substeps)
        self.sample_time = sample_time
        self.substeps = substeps
        self.set_dynamics(dynamics)

    def set_dynamics(self, dynamics: BatchDynamics) -> None:
        """Use other arms per scenario from the next call on (a payload change)."""
        if not isinstance(dynamics, UrdfBatchDynamics):
            raise RobotModelError('the URDF batch step needs URDF arms (UrdfBatchDynamics)')
        self._dynamics = dynamics

    def __call__(self, state: FloatArray, torque: FloatArray) -> None:
        """Advance state (rows q_1..q_n, dq_1..dq_n, shape (2n, N)) by one sample, in place."""
        dynamics = self._dynamics
        if dynamics.compiled:
            dynamics._kernels().plant_step(dynamics, state, torque, self.sample_time,
                                           self.substeps)
            return
        n = dynamics.joint_count
        forward = dynamics.forward_dynamics
        (half, first), (_, second), (whole, third), (_, fourth) = self._tableau
        for _ in range(self.substeps):
            start = state.copy()
            k1 = np.concatenate((start[n:], forward(start[:n], start[n:], torque)))
            stage = start + half * k1
            k2 = np.concatenate((stage[n:], forward(stage[:n], stage[n:], torque)))
            stage = start + half * k2
            k3 = np.concatenate((stage[n:], forward(stage[:n], stage[n:], torque)))
            stage = start + whole * k3
            k4 = np.concatenate((stage[n:], forward(stage[:n], stage[n:], torque)))
            state[:] = start + (first * k1 + second * k2 + third * k3 + fourth * k4)


def stack_pinocchio_models(models: Sequence[RobotModel],
                           compiled: bool | None = None) -> UrdfBatchDynamics:
    """Return N `PinocchioModel`s of one structure (one URDF, its locked joints) as a batch.

    Raises:
        RobotModelError: An empty list, a model that is not a PinocchioModel, or models of
            different joints, placements or gravity.

    """
    from .pinocchio_model import PinocchioModel
    if not models:
        raise RobotModelError('a batch needs at least one model')
    if not all(isinstance(model, PinocchioModel) for model in models):
        raise RobotModelError('a URDF batch can only take URDF arms (PinocchioModel)')
    first = models[0]
    chain = chain_from_pinocchio(first.pinocchio_model)
    checked = {id(first.urdf)}
    unique: dict[int, int] = {}
    for model in models:
        if model.joint_names != first.joint_names:
            raise RobotModelError(f'a batch needs one joint list: {model.joint_names} is not '
                                  f'{first.joint_names}')
        if id(model.urdf) not in checked:  # models changed from one load share its structure
            if not chain_from_pinocchio(model.pinocchio_model).same_structure(chain):
                raise RobotModelError(f'{model!r} has other joints, placements or gravity than '
                                      f'{first!r}: a batch needs arms of one structure')
            checked.add(id(model.urdf))
        unique.setdefault(id(model), len(unique))
    distinct = {id(model): model for model in models}
    inertias = body_inertias(chain, [distinct[key].pinocchio_model for key in unique])
    rows = np.array([unique[id(model)] for model in models], dtype=np.intp)
    order = [first.pinocchio_model.joints[first.pinocchio_model.getJointId(name)].idx_v
             for name in first.joint_names]
    return UrdfBatchDynamics(chain, inertias[rows], order, compiled)


def urdf_batch_dynamics(urdf: str | os.PathLike[str],
                        changes: Sequence[MassChange | Sequence[MassChange] | None],
                        locked_joints: Mapping[str, float] | None = None,
                        gravity: float = 9.81,
                        compiled: bool | None = None) -> UrdfBatchDynamics:
    """Return one URDF arm under N mass changes (a study's payloads) as a batch.

    Args:
        urdf: A path to a URDF file or the URDF text (`robot_model.load_urdf_model`).
        changes: Per scenario: None (the URDF's masses), a MassChange, or several applied in
            order (`with_mass_change`); equal entries share one model.
        locked_joints: Joints held at a position, as `load_urdf_model` takes them.
        gravity: Gravitational acceleration along -z [m/s^2].
        compiled: The kernels, as `UrdfBatchDynamics` takes them.

    Raises:
        RobotModelError: The URDF or a change refused, in one line naming the cause.

    """
    base = load_urdf_model(urdf, locked_joints, gravity)
    built: dict[tuple[MassChange, ...], RobotModel] = {(): base}
    models = []
    for change in changes:
        steps = () if change is None else (change,) if isinstance(change, MassChange) else tuple(
            change)
        if steps not in built:
            model = base
            for step in steps:
                model = model.with_mass_change(step)
            built[steps] = model
        models.append(built[steps])
    return stack_pinocchio_models(models, compiled)
