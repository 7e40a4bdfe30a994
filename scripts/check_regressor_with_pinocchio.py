"""
Pinocchio's joint torques and regressor against this package's, on a rigid 3-link chain.

An independent check and a measurement (docs, "Identify the robot from its own logs"),
not a test: Pinocchio's wheels and their C++ libraries take some 800 MB. Run it in a venv
of its own: `python -m venv /tmp/pin && /tmp/pin/bin/pip install pin numpy scipy numba
pyyaml && /tmp/pin/bin/python scripts/check_regressor_with_pinocchio.py`.
"""
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from fwfr_takeoff.core.dynamics.model import ChainModel  # noqa: E402

MASSES = [0.158, 0.025, 0.0285]
LENGTHS = [0.075, 0.125, 0.158]
ALONG = np.array(LENGTHS) * np.array([0.9, 0.6, 0.8])
ACROSS = np.array([0.004, -0.003, 0.002])
INERTIA = np.array([2e-5, 3e-5, 1e-5])
SAMPLES = 2000


def pinocchio_chain():
    """Return the planar chain as Pinocchio's model: joints about z, gravity along -y."""
    model = pin.Model()
    model.gravity.linear = np.array([0.0, -9.81, 0.0])
    parent = 0
    for i in range(3):
        placement = pin.SE3(np.eye(3), np.array([LENGTHS[i - 1] if i else 0.0, 0.0, 0.0]))
        joint = model.addJoint(parent, pin.JointModelRZ(), placement, f'j{i + 1}')
        body = pin.Inertia(MASSES[i], np.array([ALONG[i], ACROSS[i], 0.0]),
                           np.diag([0.0, 0.0, INERTIA[i]]))
        model.appendBodyToJoint(joint, body, pin.SE3.Identity())
        parent = joint
    return model


def main():
    """Print the differences, the columns' ranks and the time a sample takes."""
    model = pinocchio_chain()
    data = model.createData()
    chain = ChainModel(MASSES, LENGTHS, 9.81, ALONG, ACROSS, INERTIA)
    q, dq, ddq = np.random.default_rng(0).normal(size=(3, SAMPLES, 3))
    parameters = np.concatenate([model.inertias[i + 1].toDynamicParameters() for i in range(3)])
    ours = chain.regressor(q, dq, ddq) @ chain.base_parameters
    theirs = np.array([pin.rnea(model, data, q[k], dq[k], ddq[k]) for k in range(SAMPLES)])
    regressors = [pin.computeJointTorqueRegressor(model, data, q[k], dq[k], ddq[k])
                  for k in range(SAMPLES)]
    through = np.array([y @ parameters for y in regressors])
    print(f'max |Pinocchio - ours| over {SAMPLES} random states (N·m): torques '
          f'{np.abs(theirs - ours).max():.2e}, regressor x parameters '
          f'{np.abs(through - ours).max():.2e}')
    stacked = np.vstack(regressors[:200])
    own = np.vstack(chain.regressor(q[:200], dq[:200], ddq[:200]))
    print(f'columns (rank): Pinocchio {stacked.shape[1]} ({np.linalg.matrix_rank(stacked)}), '
          f'ours {own.shape[1]} ({np.linalg.matrix_rank(own)})')
    start = time.perf_counter()
    for k in range(SAMPLES):
        pin.computeJointTorqueRegressor(model, data, q[k], dq[k], ddq[k])
    per_pinocchio = (time.perf_counter() - start) / SAMPLES
    start = time.perf_counter()
    chain.regressor(q, dq, ddq)
    per_ours = (time.perf_counter() - start) / SAMPLES
    print(f'a sample: Pinocchio {per_pinocchio * 1e6:.1f} µs (a call each), ours '
          f'{per_ours * 1e6:.1f} µs (one call for all)')


if __name__ == '__main__':
    main()
