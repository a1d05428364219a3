"""Where the observer's error comes from, against EXACT generalized forces.

Records ``--num-envs`` Go1s walking on flat ground under a force profile of
``bench_observer.py`` (driven by a low-level checkpoint, randomization and noise
off), and re-runs every physics step of every robot in its own ``MjData`` to read
what MuJoCo applied: contact, joint-limit and friction/damping generalized forces
and the push (``qfrc_constraint`` split by constraint type, ``qfrc_passive``,
``J^T xfrc_applied``), converted to Pinocchio's convention. Then it feeds the
observer the recorded samples and prints:

* the error of the observer's unfiltered interval force ``tau_ext_k`` against the
  exact one, per group of rows (trunk linear [N], trunk angular [N m], joints
  [N m]), with the velocity filter's estimate and with the true trunk velocity;
* the trunk-force RMSE of the observer against the applied push, both ways (scored
  as ``bench_observer_walking.py``: 0.3 s after each change of the push, until 0.5 s
  before a fall; no sensor noise here).

It is how the walking observer's fixes were found (docs/benchmarks.md); use it to check a
change to the observer or to the simulator's sensor model.

    python benchmarks/observer_replay.py [--low go1_low] [--num-envs 4] [--speed 0.5]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import mujoco
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_observer_walking import DURATION, SETTLE, _scenario

from hybrid_hac.estimation import ExternalForceObserver
from hybrid_hac.eval import build_script, scenario_env_config, scenario_from_dict
from hybrid_hac.policy.checkpoint import resolve_checkpoint
from hybrid_hac.rl import load_low_level_policy
from hybrid_hac.robot import quat_to_rotmat_wxyz
from hybrid_hac.sim import LocomotionEnv
from hybrid_hac.sim.backend import CONTROL_SPEC, STATE_SPEC
from hybrid_hac.sim.sampling import env_proprio_samples

_C = mujoco.mjtConstraint
_CONTACT = (
    _C.mjCNSTR_CONTACT_PYRAMIDAL,
    _C.mjCNSTR_CONTACT_ELLIPTIC,
    _C.mjCNSTR_CONTACT_FRICTIONLESS,
)


def _exact_generalized_force(m, d, trunk: int) -> np.ndarray:
    """(nv,) MuJoCo-convention generalized force of contacts, limits, friction,
    damping and the trunk push of the step ``d`` just took."""
    nefc = d.nefc
    J = d.efc_J.reshape(nefc, m.nv) if nefc else np.zeros((0, m.nv))
    g = J.T @ d.efc_force if nefc else np.zeros(m.nv)  # all constraint types
    g = g + d.qfrc_passive
    if np.any(d.xfrc_applied[trunk]):
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacBodyCom(m, d, jp, jr, trunk)
        g = g + jp.T @ d.xfrc_applied[trunk, :3] + jr.T @ d.xfrc_applied[trunk, 3:]
    return g


def record(policy, name: str, n: int, speed: float, seed: int):
    """Samples, exact generalized forces (Pinocchio convention), true velocities and
    pushes of each robot's first episode."""
    sc = scenario_from_dict(_scenario(name, n, speed, seed))
    cfg = dataclasses.replace(scenario_env_config(sc), initial_yaw=0.0, num_threads=1)
    env = LocomotionEnv(cfg, seed=seed)
    env.set_disturbance_script(build_script(sc, n))
    robot, lay = env.robot, env.layout
    m = env.models[0]
    d = mujoco.MjData(m)
    calls = []
    step = env.backend.step

    def logged(state, control):
        calls.append((state.copy(), control.copy()))
        return step(state, control)

    env.backend.step = logged
    pv, qj = robot.pin_joint_v_index, lay.qvel_joints
    rec = [dict(samples=[], tau=[], v=[], f=[], fell=np.inf) for _ in range(n)]
    alive = np.ones(n, bool)
    obs = env.reset()
    with torch.inference_mode():
        for _ in range(round((SETTLE + DURATION) / env.dt)):
            h = torch.from_numpy(np.ascontiguousarray(obs["history"], dtype=np.float32))
            calls.clear()
            obs, _, _, info = env.step(policy.act_inference(h).numpy().astype(np.float64))
            p = env.proprio()
            state0, control = calls[-1]
            for i in np.flatnonzero(alive):
                st = state0[i].copy()
                for j in range(control.shape[1]):
                    mujoco.mj_setState(m, d, st, STATE_SPEC)
                    mujoco.mj_setState(m, d, control[i, j], CONTROL_SPEC)
                    q0 = d.qpos[3:7].copy()
                    v0 = d.qvel[0:3].copy()
                    mujoco.mj_step(m, d)
                    g = _exact_generalized_force(m, d, lay.trunk_body)
                    R = quat_to_rotmat_wxyz(q0 / np.linalg.norm(q0))
                    out = np.zeros(18)
                    out[0:3] = R.T @ g[0:3]  # MuJoCo: world linear; Pinocchio: local
                    out[3:6] = g[3:6]
                    out[pv] = g[qj]
                    rec[i]["tau"].append(out)
                    rec[i]["v"].append(v0)
                    st = np.empty(mujoco.mj_stateSize(m, STATE_SPEC))
                    mujoco.mj_getState(m, d, st, STATE_SPEC)
                samples = env_proprio_samples(p, i)
                rec[i]["samples"] += samples
                rec[i]["f"] += [info["truth"].force_world[i].copy()] * len(samples)
            for i in np.flatnonzero(alive & info["failures"]):
                rec[i]["fell"] = rec[i]["samples"][-1].timestamp
            alive &= ~info["failures"]
    env.close()
    return robot, rec


def analyse(robot, rec, true_velocity: bool) -> dict:
    groups = {"trunk linear [N]": slice(0, 3), "trunk angular [N m]": slice(3, 6)}
    err = {k: [] for k in [*groups, "joints [N m]"]}
    force_err = []
    for r in rec:
        # Trunk force scored as in bench_observer_walking.py: not within 0.3 s of a
        # change of the push, not in the last 0.5 s before a fall.
        f = np.array(r["f"])
        t = np.array([s.timestamp for s in r["samples"]])
        changes = t[1:][np.any(np.diff(f, axis=0) != 0, axis=1)]
        scored = t < r["fell"] - 0.5
        for c in changes:
            scored &= ~((t >= c) & (t < c + 0.3))
        # The reference engine: the true-velocity run replaces its filter's correction.
        obs = ExternalForceObserver(robot, dt=0.005, strict=False, engine="numpy")
        if true_velocity:
            obs.momentum_velocity_tau = 0.0
            correct = obs.kf.correct
            box = {}

            def corrected(legs, conf, correct=correct, box=box, obs=obs):
                correct(legs, conf)
                obs.kf.kf.x[:, 0] = box["v"]

            obs.kf.correct = corrected
        for k, s in enumerate(r["samples"]):
            if true_velocity:
                box["v"] = r["v"][k]
            e = obs.update(s)
            if k == 0 or s.timestamp < SETTLE + 0.3:
                continue
            d = obs.observer.external_force_mean - r["tau"][k - 1]
            for name, sl in groups.items():
                err[name].append(d[sl])
            err["joints [N m]"].append(d[6:])
            if e.healthy and scored[k]:
                force_err.append(e.force_world - r["f"][k])
    out = {k: np.sqrt(np.mean(np.square(v), axis=0)) for k, v in err.items()}
    out["trunk force RMSE x/y/z [N]"] = np.sqrt(np.mean(np.square(force_err), axis=0))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--low", default="go1_low")
    ap.add_argument("--profile", default="x_steps_15_30N")
    ap.add_argument("--num-envs", type=int, default=4)
    ap.add_argument("--speed", type=float, default=0.5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    policy, _, _ = load_low_level_policy(resolve_checkpoint(args.low, "go1_low", "low-level"))
    robot, rec = record(policy, args.profile, args.num_envs, args.speed, args.seed)
    for true_v in (False, True):
        label = "true trunk velocity" if true_v else "the observer's own velocity"
        print(f"-- {label}: RMS error per row of tau_ext_k, and of the trunk force")
        for k, v in analyse(robot, rec, true_v).items():
            print(f"  {k:28s} {np.array2string(v, precision=2, max_line_width=120)}")


if __name__ == "__main__":
    main()
