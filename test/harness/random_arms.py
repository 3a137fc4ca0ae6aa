"""Random fixed-base arms as URDF text, random payloads and states: batch dynamics tests."""
import math

from dsmc_ros.core.robot_model import LinkMass, MassChange, PointPayload
import numpy as np


def random_arm(seed: int) -> str:
    """Return a random fixed-base arm of 1 to 7 moving joints as URDF text.

    Revolute, continuous and prismatic joints, along unit axes (either sign) or oblique ones,
    random placements and inertias; with some fixed joints and massive links fixed in
    between (pinocchio merges them), some branches (a tree) and the joints listed in a
    shuffled order (the model's order is the file's, pinocchio's is depth-first).
    """
    rng = np.random.default_rng(seed)
    count = int(rng.integers(1, 8))
    links, joints = ['<link name="base"/>'], []

    def numbers(values):
        return ' '.join(f'{v:.6f}' for v in values)

    def link(name, massless=False):
        if massless:
            return f'<link name="{name}"/>'
        principal = rng.uniform(0.01, 0.2, 3)
        diagonal = (principal[0] + principal[1], principal[1] + principal[2],
                    principal[0] + principal[2])  # the triangle inequality holds
        return (f'<link name="{name}"><inertial><origin xyz="{numbers(rng.uniform(-.3, .3, 3))}"'
                f' rpy="{numbers(rng.uniform(-3, 3, 3))}"/><mass value="'
                f'{rng.uniform(0.2, 5):.4f}"/><inertia ixx="{diagonal[0]}" ixy="0.001" ixz="0"'
                f' iyy="{diagonal[1]}" iyz="0" izz="{diagonal[2]}"/></inertial></link>')

    moving = ['base']
    for i in range(count):
        parent = moving[-1] if rng.random() < 0.75 else moving[int(rng.integers(len(moving)))]
        if rng.random() < 0.25:  # a fixed link in between, merged into its parent's body
            fixed = f'f{i}'
            links.append(link(fixed, massless=rng.random() < 0.5))
            origin = (f'<origin xyz="{numbers(rng.uniform(-.3, .3, 3))}" '
                      f'rpy="{numbers(rng.uniform(-3, 3, 3))}"/>')
            joints.append(f'<joint name="fixed{i}" type="fixed"><parent link="{parent}"/>'
                          f'<child link="{fixed}"/>{origin}</joint>')
            parent = fixed
        kind = rng.choice(['revolute', 'continuous', 'prismatic'], p=[0.45, 0.25, 0.3])
        axis = (np.eye(3)[int(rng.integers(3))] * rng.choice([-1, 1]) if rng.random() < 0.5
                else rng.normal(size=3))
        limit = ('<limit effort="50" velocity="1"/>' if kind == 'continuous'
                 else '<limit lower="-3" upper="3" effort="50" velocity="1"/>')
        joints.append(f'<joint name="j{i}" type="{kind}"><parent link="{parent}"/>'
                      f'<child link="l{i}"/><origin xyz="{numbers(rng.uniform(-.5, .5, 3))}"'
                      f' rpy="{numbers(rng.uniform(-3, 3, 3))}"/><axis xyz="{numbers(axis)}"/>'
                      f'{limit}</joint>')
        links.append(link(f'l{i}'))
        moving.append(f'l{i}')
    order = rng.permutation(len(joints))
    return ('<robot name="arm">' + ''.join(links) + ''.join(joints[i] for i in order)
            + '</robot>')


def random_changes(model, rng, count):
    """Return `count` models: the model itself and random payloads and link mass changes."""
    frames = [joint.child for joint in model.urdf.moving_joints]
    models = [model]
    for _ in range(count - 1):
        link = frames[int(rng.integers(len(frames)))]
        change = MassChange(
            links=(LinkMass(link, float(rng.uniform(0.1, 6.0)),
                            tuple(rng.uniform(-0.2, 0.2, 3))),),
            payloads=(PointPayload(frames[-1], float(rng.uniform(0.1, 5.0)),
                                   tuple(rng.uniform(-0.1, 0.1, 3))),))
        models.append(model.with_mass_change(change) if rng.random() < 0.8 else model)
    return models


def random_state(rng, n, count):
    return (rng.uniform(-2 * math.pi, 2 * math.pi, (n, count)), rng.uniform(-5, 5, (n, count)),
            rng.uniform(-50, 50, (n, count)))
