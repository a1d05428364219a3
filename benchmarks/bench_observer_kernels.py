"""The compiled observer's three kernel calls alone, per sample (numba dispatch included).

    python benchmarks/bench_observer_kernels.py

Feeds a standing sample 50 times, then times 5,000 rounds of ``pre``, ``mid`` and
``post`` on fixed Pinocchio outputs, 7 times; prints ``kernels_us MIN MEDIAN`` [us per
sample]. Compare two commits by running it in each tree alternately on one core.
"""

import statistics
import time

import numpy as np
import pinocchio as pin

from hybrid_hac.estimation import ExternalForceObserver
from hybrid_hac.estimation.types import ProprioSample
from hybrid_hac.robot import load_robot

robot = load_robot("go1")
obs = ExternalForceObserver(robot, dt=0.005)
samp = ProprioSample(
    joint_pos=np.tile([0.0, 0.8, -1.6], 4),
    joint_vel=np.zeros(12),
    joint_torque=np.tile([0.0, 0.0, 8.0], 4),
    gyro=np.zeros(3),
    accel=np.array([0.0, 0.0, 9.81]),
    quat_wxyz=np.array([1.0, 0.0, 0.0, 0.0]),
)
for _ in range(50):
    obs.update(samp)
core = obs._core
buf = obs._buf
model, data = obs.kinematics.model, obs._pin_data
q = core.q.copy()
pin.computeJointJacobians(model, data, q)
J = [pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED) for f in obs._frame_ids]
M = pin.crba(model, obs._pin_data_dyn, q)
nle = pin.nonLinearEffects(model, obs._pin_data_dyn, q, core.v)
res = []
for _round in range(7):
    t0 = time.perf_counter()
    for _ in range(5000):
        core.pre(buf, 0.005)
        core.mid(J[0], J[1], J[2], J[3], buf, 0.005)
        core.post(M, nle, buf, core.no_flags, False, 0.005, True)
    res.append((time.perf_counter() - t0) / 5000 * 1e6)
print("kernels_us", round(min(res), 2), round(statistics.median(res), 2))
