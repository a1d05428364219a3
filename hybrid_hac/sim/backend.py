"""Physics backends: step N robots' MuJoCo models for a few physics steps at once.

A backend takes the full physics state of every robot ``[N, nstate]`` and open-loop
controls for ``nstep`` physics steps ``[N, nstep, ncontrol]`` (actuator targets and
the trunk's applied wrench), and returns the states and sensor readings after each
step. The environment never touches ``MjData``; everything it reads is in these
arrays, so the CPU (``mujoco.rollout``) and GPU (MuJoCo Warp) engines are
interchangeable.

``MujocoBackend`` uses ``mujoco.rollout`` with a persistent thread pool: the whole
policy step (``decimation`` physics steps of every robot) runs in C++ threads with
the GIL released and no Python between physics steps.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import rollout

__all__ = ["CONTROL_SPEC", "STATE_SPEC", "MujocoBackend", "StateLayout"]

STATE_SPEC = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
"""State vector: time, qpos, qvel, act (and plugin/history state, empty here)."""
CONTROL_SPEC = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED)
"""Control vector: ctrl (nu) then xfrc_applied (6 nbody: force, torque per body)."""


@dataclass(frozen=True)
class StateLayout:
    """Offsets of the parts of :data:`STATE_SPEC` and :data:`CONTROL_SPEC` vectors."""

    nstate: int
    ncontrol: int
    time: int
    qpos: slice
    qvel: slice
    ctrl: slice
    xfrc: slice

    @classmethod
    def from_model(cls, m: mujoco.MjModel) -> StateLayout:
        def offset(spec: int, part: int) -> int:
            off = 0
            bit = 1
            while bit < part:
                if spec & bit:
                    off += mujoco.mj_stateSize(m, bit)
                bit <<= 1
            return off

        S = mujoco.mjtState
        t = offset(STATE_SPEC, int(S.mjSTATE_TIME))
        qp = offset(STATE_SPEC, int(S.mjSTATE_QPOS))
        qv = offset(STATE_SPEC, int(S.mjSTATE_QVEL))
        c = offset(CONTROL_SPEC, int(S.mjSTATE_CTRL))
        x = offset(CONTROL_SPEC, int(S.mjSTATE_XFRC_APPLIED))
        return cls(
            nstate=mujoco.mj_stateSize(m, STATE_SPEC),
            ncontrol=mujoco.mj_stateSize(m, CONTROL_SPEC),
            time=t,
            qpos=slice(qp, qp + m.nq),
            qvel=slice(qv, qv + m.nv),
            ctrl=slice(c, c + m.nu),
            xfrc=slice(x, x + 6 * m.nbody),
        )


class MujocoBackend:
    """CPU MuJoCo over a list of per-robot models, stepped by ``mujoco.rollout``.

    Args:
        models: one ``MjModel`` per robot (same size signature; each may carry its own
            randomized parameters and height field).
        num_threads: worker threads (0 = ``os.cpu_count()``).
    """

    name = "mujoco"

    def __init__(self, models: list[mujoco.MjModel], num_threads: int = 0):
        self.models = models
        self.num_threads = num_threads or os.cpu_count() or 1
        self.datas = [mujoco.MjData(models[0]) for _ in range(self.num_threads)]
        self.layout = StateLayout.from_model(models[0])
        self.nsensordata = models[0].nsensordata
        self._rollout = rollout.Rollout(nthread=self.num_threads)
        self._state_out: np.ndarray | None = None
        self._sens_out: np.ndarray | None = None

    def step(self, state: np.ndarray, control: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance every robot ``control.shape[1]`` physics steps.

        Args:
            state: [N, nstate] initial states.
            control: [N, nstep, ncontrol] controls per physics step.

        Returns:
            ``(states [N, nstep, nstate], sensordata [N, nstep, nsensordata])``; the
            arrays are reused by the next call (copy what must outlive it).
        """
        n, nstep = control.shape[0], control.shape[1]
        if self._state_out is None or self._state_out.shape[:2] != (n, nstep):
            self._state_out = np.empty((n, nstep, self.layout.nstate))
            self._sens_out = np.empty((n, nstep, self.nsensordata))
            self._warmstart = np.zeros((n, self.models[0].nv))
        self._rollout.rollout(
            self.models,
            self.datas,
            state,
            control,
            control_spec=CONTROL_SPEC,
            skip_checks=True,
            nstep=nstep,
            # Each policy step's first physics step starts the solver from zero, so a
            # result never depends on which thread's MjData ran the robot before.
            initial_warmstart=self._warmstart,
            state=self._state_out,
            sensordata=self._sens_out,
        )
        return self._state_out, self._sens_out

    def close(self) -> None:
        """Stop the thread pool."""
        self._rollout.close()
