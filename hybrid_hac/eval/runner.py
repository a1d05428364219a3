"""Run a scenario for several controllers on the same seeds; record, score, report.

``run_scenario(scenario, controllers, out_dir)`` builds a fresh environment per
controller from the same seed (same terrain, randomization draws and initial states;
the disturbance draws come from their own stream and are identical too), runs one
episode of ``scenario.episode_length``, records the time series of :class:`Recording`,
scores them with :mod:`hybrid_hac.eval.metrics` and writes to ``out_dir``:

* ``metrics.json``: every metric of every controller, plus the scenario;
* ``table.md``: the paper's Table II layout (controllers as columns);
* ``plots/*.png``: force truth vs both estimates, command vs velocity, torque and
  power (robot 0);
* ``series_<controller>.npz``: the series of the first ``save_robots`` robots.

Timing within a policy step t (dt = 20 ms): the controller acts on the observation
made at the end of step t-1 and its estimates are compared with the truth of step
t-1 (``obs["force_body"]``, ``obs["base_lin_vel_body"]``); the scheduled command for
t+1 is written before the step, so the observation the policy sees at t+1 carries
it. Velocity, torque, power and attitude are those of step t.

Only each robot's first episode is scored (a robot that fails is reset by the
environment; its later samples are masked out).
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hybrid_hac.config import replace, to_dict
from hybrid_hac.eval import metrics as M
from hybrid_hac.eval.controllers import Controller, build_controllers
from hybrid_hac.eval.disturbance import build_script
from hybrid_hac.eval.scenario import Scenario, scenario_env_config
from hybrid_hac.sim.config import EnvConfig

__all__ = ["Recording", "paired_survival_table", "record_controller", "run_scenario", "score"]

log = logging.getLogger(__name__)

_VEC_KEYS = (
    "force_learned_body",
    "velocity_learned_body",
    "force_observer_body",
    "velocity_observer_body",
    "force_fused_body",
    "residual",
)


@dataclass
class Recording:
    """Time series of one controller's run; ``[T, N, ...]``, T policy steps.

    Attributes:
        time: ``[T]`` episode time at the end of each step [s].
        valid: ``[T, N]`` bool, first episode.
        failures: ``[T, N]`` bool.
        time_outs: ``[T, N]`` bool.
        command: ``[T, N, 3]`` the scheduled (user) command [m/s, m/s, rad/s].
        command_seen: ``[T, N, 3]`` command + residual in the observation acted on.
        velocity_body: ``[T, N, 3]`` true trunk velocity at the end of the step [m/s].
        yaw_rate: ``[T, N]`` trunk z angular velocity, last physics sample [rad/s].
        force_world: ``[T, N, 3]`` true external force during the step [N].
        force_body_prev: ``[T, N, 3]`` true force of step t-1, trunk frame (what the
            estimators at step t estimate) [N].
        velocity_body_prev: ``[T, N, 3]`` true velocity at the end of step t-1 [m/s].
        quat_wxyz: ``[T, N, 4]`` trunk orientation at the end of the step.
        tau_abs_mean: ``[T, N, 12]`` mean over physics samples of |tau| [N m].
        tau_abs_max: ``[T, N, 12]`` max over physics samples of |tau| [N m].
        power_abs: ``[T, N]`` mean over physics samples of sum_j |tau_j dq_j| [W].
        power_positive: ``[T, N]`` mean of sum_j max(tau_j dq_j, 0) [W].
        trunk_pos_saved: ``[T, K, 3]`` trunk position of the first K robots, world [m].
        joint_pos_saved: ``[T, K, 12]`` their joint angles (last physics sample) [rad].
        leash_force_world: ``[T, N, 3]`` a leash's pull (scenarios with one) [N].
        leash_distance: ``[T, N]`` trunk-to-anchor distance [m].
        leash_anchor_saved: ``[T, K, 2]`` the anchor of the first K robots, world [m].
        est: controller records: ``force_learned_body`` etc. ``[T, N, 3]``, ``mode``
            ``[T, N]`` (see :mod:`hybrid_hac.eval.controllers`).
        modes: names of the mode codes.
        wall_time_s: run time [s].
    """

    time: np.ndarray
    valid: np.ndarray
    failures: np.ndarray
    time_outs: np.ndarray
    command: np.ndarray
    command_seen: np.ndarray
    velocity_body: np.ndarray
    yaw_rate: np.ndarray
    force_world: np.ndarray
    force_body_prev: np.ndarray
    velocity_body_prev: np.ndarray
    quat_wxyz: np.ndarray
    tau_abs_mean: np.ndarray
    tau_abs_max: np.ndarray
    power_abs: np.ndarray
    power_positive: np.ndarray
    trunk_pos_saved: np.ndarray | None = None
    joint_pos_saved: np.ndarray | None = None
    leash_force_world: np.ndarray | None = None
    leash_distance: np.ndarray | None = None
    leash_anchor_saved: np.ndarray | None = None
    est: dict[str, np.ndarray] = field(default_factory=dict)
    modes: tuple[str, ...] = ()
    wall_time_s: float = 0.0

    def arrays(self, robots: int | None = None) -> dict[str, np.ndarray]:
        """All series as a flat dict (the first ``robots`` robots), for ``np.savez``."""
        sel = slice(None) if robots is None else slice(0, robots)
        out = {"time": self.time}
        for k, v in self.__dict__.items():
            if isinstance(v, np.ndarray) and v.ndim >= 2:
                out[k] = v[:, sel]
        for k, v in self.est.items():
            out[f"est_{k}"] = v[:, sel]
        return out


class _one_torch_thread:
    """Run the controllers' torch inference on one thread while recording.

    The policies' batches are small (2-1024 robots x a few hundred inputs) and MuJoCo's
    own thread pool steps the robots in between; torch's OpenMP workers spin for a
    while after each call and take the cores from MuJoCo's. Measured on two cores with a
    training run beside it (cable-pulley, hac-low, 2 robots, 10 s): 2.4 s with one
    thread, 47 s with two.
    """

    def __init__(self):
        try:
            import torch
        except ImportError:  # a controller without torch
            self._torch = None
            return
        self._torch, self._previous = torch, torch.get_num_threads()
        torch.set_num_threads(1)

    def restore(self) -> None:
        if self._torch is not None:
            self._torch.set_num_threads(self._previous)


def record_controller(
    scenario: Scenario,
    controller: Controller,
    num_envs: int | None = None,
    save_robots: int = 8,
    env_config: EnvConfig | None = None,
) -> Recording:
    """Run one controller through the scenario and record it (see :class:`Recording`).

    ``save_robots``: robots whose trunk position and joint angles are kept (for videos).
    ``env_config``: the environment in place of the scenario's
    (:func:`~.scenario.scenario_env_config`; e.g. one randomization range changed).
    A controller with a ``history_length`` attribute gets an environment with that
    history (its low-level policy's H); otherwise the scenario's. One with a
    ``force_history_length`` (a policy that reads the privileged observation) gets
    that many force entries in it.
    """
    from hybrid_hac.sim.env import LocomotionEnv

    cfg = scenario_env_config(scenario, num_envs) if env_config is None else env_config
    history = getattr(controller, "history_length", None)
    if history is not None:  # the history its low-level policy reads
        cfg = replace(cfg, history_length=int(history))
    force_history = getattr(controller, "force_history_length", None)
    if force_history is not None:
        cfg = replace(cfg, force_history_length=int(force_history))
    n = cfg.num_envs
    env = LocomotionEnv(cfg, seed=scenario.seed)
    threads = _one_torch_thread()
    try:
        script = build_script(scenario, n)
        env.set_disturbance_script(script)
        leash = scenario.disturbances.leash
        obs = env.reset()
        controller.reset(env)
        steps = cfg.max_episode_steps
        dt = env.dt
        cmd_slice = env.obs_layout.slice("command")
        scheduled = scenario.random_commands is None
        if scheduled:
            # The command of every policy step, looked up once.
            table = np.array([scenario.command_at(k * dt) for k in range(steps + 2)])
        buf: dict[str, list] = {}

        def put(key, value):
            buf.setdefault(key, []).append(np.array(value, copy=True))

        ended = np.zeros(n, bool)
        keep = min(n, save_robots)
        t0 = time.perf_counter()
        for _ in range(steps):
            put("command", env.commands)
            put("command_seen", obs["policy"][:, cmd_slice])
            put("force_body_prev", obs["force_body"])
            put("velocity_body_prev", obs["base_lin_vel_body"])
            actions, rec = controller.act(obs, env)
            for k in _VEC_KEYS:
                put(k, rec.get(k, np.full((n, 3), np.nan)))
            put("mode", rec.get("mode", np.full(n, -1)))
            if scheduled:
                env.commands[:] = table[np.minimum(env.episode_step + 1, steps + 1)]
            obs, _, done, info = env.step(actions)
            truth = info["truth"]
            p = env.proprio()
            # The motors' output (within the torque limits), as the paper reports it;
            # p["joint_torque"] is what the joints received under MuJoCo's implicit
            # damping, which exceeds the limits at impacts (the estimators read it).
            tau = p["motor_torque"]
            pw = tau * p["joint_vel"]
            put("done", done)
            put("failures", info["failures"])
            put("time_outs", info["time_outs"])
            put("velocity_body", truth.base_lin_vel_body)
            put("yaw_rate", p["gyro"][:, -1, 2])
            put("force_world", truth.force_world)
            put("quat_wxyz", truth.trunk_quat_wxyz)
            put("tau_abs_mean", np.abs(tau).mean(axis=1))
            put("tau_abs_max", np.abs(tau).max(axis=1))
            put("power_abs", np.abs(pw).sum(axis=-1).mean(axis=1))
            put("power_positive", np.clip(pw, 0, None).sum(axis=-1).mean(axis=1))
            if leash is not None:
                put("leash_force_world", truth.leash_force_world)
                put("leash_distance", truth.leash_distance)
                put("leash_anchor_saved", truth.leash_anchor_world[:keep])
            put("trunk_pos_saved", truth.trunk_pos_world[:keep])
            put("joint_pos_saved", p["joint_pos"][:keep, -1])
            ended |= done
            if ended.all():  # every robot's first episode is over: nothing left to score
                break
        wall = time.perf_counter() - t0
    finally:
        threads.restore()
        env.close()
    a = {k: np.stack(v) for k, v in buf.items()}
    return Recording(
        time=dt * np.arange(1, len(a["done"]) + 1),
        valid=M.first_episode_mask(a["done"]),
        failures=a["failures"],
        time_outs=a["time_outs"],
        command=a["command"],
        command_seen=a["command_seen"],
        velocity_body=a["velocity_body"],
        yaw_rate=a["yaw_rate"],
        force_world=a["force_world"],
        force_body_prev=a["force_body_prev"],
        velocity_body_prev=a["velocity_body_prev"],
        quat_wxyz=a["quat_wxyz"],
        tau_abs_mean=a["tau_abs_mean"],
        tau_abs_max=a["tau_abs_max"],
        power_abs=a["power_abs"],
        power_positive=a["power_positive"],
        trunk_pos_saved=a["trunk_pos_saved"],
        joint_pos_saved=a["joint_pos_saved"],
        leash_force_world=a.get("leash_force_world"),
        leash_distance=a.get("leash_distance"),
        leash_anchor_saved=a.get("leash_anchor_saved"),
        est={k: a[k] for k in (*_VEC_KEYS, "mode")},
        modes=tuple(getattr(controller, "modes", ())),
        wall_time_s=wall,
    )


def score(rec: Recording, scenario: Scenario) -> dict:
    """Every metric of one recording (a JSON-ready dict; see :mod:`.metrics`)."""
    v = rec.valid
    n = v.shape[1]
    kept = M.survived(rec.failures, v)
    lo, hi = M.wilson_interval(int(kept.sum()), int(n))
    out: dict = {
        "num_robots": int(n),
        "survival_rate": float(kept.mean()),
        "survival_ci95_low": lo,
        "survival_ci95_high": hi,
        "failures": int((~kept).sum()),
        "left_tile": int(
            (rec.time_outs & v & (rec.time < scenario.episode_length - 1e-6)[:, None])
            .any(axis=0)
            .sum()
        ),
        "scored_time_s": float(v.sum(axis=0).mean() * (rec.time[0] if len(rec.time) else 0.0)),
        "wall_time_s": rec.wall_time_s,
    }
    out.update(M.torque_metrics(rec.tau_abs_mean, rec.tau_abs_max, v))
    out.update(M.power_metrics(rec.power_abs, rec.power_positive, v))
    out.update(M.attitude_metrics(rec.quat_wxyz, v))
    # The guided walk's names for two of them (the same numbers).
    out["joint_torque_mean"] = out["mean_joint_torque"]
    out["joint_torque_max"] = out["peak_joint_torque"]
    leash = scenario.disturbances.leash
    if leash is not None and rec.leash_force_world is not None:
        t_start = rec.time - rec.time[0]
        pulled = v & (t_start >= leash.start - 1e-9)[:, None]
        out.update(M.interaction_metrics(rec.leash_force_world, rec.leash_distance, pulled))
    out["tracking"] = M.tracking_rmse(rec.velocity_body, rec.yaw_rate, rec.command, v)
    out["tracking_seen_command"] = M.tracking_rmse(
        rec.velocity_body, rec.yaw_rate, rec.command_seen, v
    )
    t_start = rec.time - rec.time[0]  # start time of each step [s]
    phases = []
    for a, b in scenario.phase_bounds():
        in_phase = (t_start >= a - 1e-9) & (t_start < b - 1e-9)
        m = v & in_phase[:, None]
        phases.append(
            {
                "start": a,
                "end": b,
                "command": list(scenario.command_at(a))
                if scenario.random_commands is None
                else None,
                **M.tracking_rmse(rec.velocity_body, rec.yaw_rate, rec.command, m),
                "estimation": _estimation(rec, m),
            }
        )
    out["phases"] = phases
    out["estimation"] = _estimation(rec, v)
    res = rec.est["residual"]
    out["residual"] = M.residual_metrics(res, v)
    out["residual"]["gain_vs_true_force"] = M.compliance_gain(res, rec.force_body_prev, v)
    if rec.modes:
        out["mode_shares"] = M.mode_shares(rec.est["mode"], rec.modes, v)
    return out


def paired_survival_table(recordings: dict[str, Recording]) -> dict[str, dict]:
    """Every pair of controllers compared robot by robot (:func:`~.metrics.paired_survival`):
    ``"a vs b"`` -> its counts and p-value (pairs whose robot counts differ are left out)."""
    kept = {k: M.survived(r.failures, r.valid) for k, r in recordings.items()}
    out = {}
    names = list(kept)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            if kept[a].shape == kept[b].shape:
                out[f"{a} vs {b}"] = M.paired_survival(kept[a], kept[b])
    return out


def _estimation(rec, valid: np.ndarray) -> dict:
    """Force [N] and velocity [m/s] estimation errors (trunk frame) of the learned
    heads, the observer and their fusion (force only) over the ``valid`` [T, N]
    samples (a quantity an estimator never estimated in the run is left out: the
    DCC baseline's force, the fusion's velocity);
    ``force_settled``: the force's outside the 0.3 s after each change of the true
    force (:func:`~.metrics.settled_mask`)."""
    est = {}
    dt = float(rec.time[0]) if len(rec.time) else 0.0
    settled = valid & M.settled_mask(rec.force_world, dt)
    for who in ("learned", "observer", "fused"):
        out = {}
        f = rec.est.get(f"force_{who}_body")
        if f is not None and np.isfinite(f).any():
            out["force"] = M.estimation_rmse(f, rec.force_body_prev, valid)
            out["force_settled"] = M.estimation_rmse(f, rec.force_body_prev, settled)
        vel = rec.est.get(f"velocity_{who}_body")
        if vel is not None and np.isfinite(vel).any():
            out["velocity"] = M.estimation_rmse(vel, rec.velocity_body_prev, valid)
        if out:
            est[who] = out
    return est


def _json_safe(x):
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_safe(v) for v in x]
    if isinstance(x, float | np.floating):
        f = float(x)
        return f if math.isfinite(f) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def run_scenario(
    scenario: Scenario,
    controllers: list | tuple | None = None,
    out_dir: str | Path = "runs/eval",
    num_envs: int | None = None,
    low: str | Path | None = None,
    high: str | Path | None = None,
    plots: bool = True,
    save_robots: int = 8,
    baselines: dict[str, str | Path] | None = None,
) -> dict:
    """Run every controller through ``scenario`` and write the report.

    Args:
        scenario: the experiment.
        controllers: names, variant labels or controller objects
            (:func:`~hybrid_hac.eval.controllers.build_controllers`); ``None`` = the
            scenario's controllers and variants.
        out_dir: output folder (created).
        num_envs: robots (default the scenario's).
        low, high: checkpoints for controllers given by name.
        plots: write the PNG plots (matplotlib).
        save_robots: robots whose series go to ``series_<name>.npz``.
        baselines: baseline name -> checkpoint, for ``dcc`` and the like.

    Returns:
        The content of ``metrics.json``: ``{"scenario": ..., "controllers": {name:
        metrics}, "files": {...}}`` (non-finite numbers become ``None``).
    """
    from hybrid_hac.eval.report import markdown_table, write_plots

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    built = build_controllers(scenario, controllers, low=low, high=high, baselines=baselines)
    results: dict[str, dict] = {}
    recordings: dict[str, Recording] = {}
    files: dict[str, str] = {}
    for ctrl in built:
        log.info("scenario %s: running %s", scenario.name, ctrl.name)
        rec = record_controller(scenario, ctrl, num_envs, save_robots)
        recordings[ctrl.name] = rec
        results[ctrl.name] = score(rec, scenario)
        path = out / f"series_{ctrl.name}.npz"
        np.savez_compressed(path, **rec.arrays(save_robots))
        files[f"series_{ctrl.name}"] = str(path)
        log.info(
            "%s: survival %.2f, mean power %.1f W (%.1f s)",
            ctrl.name,
            results[ctrl.name]["survival_rate"],
            results[ctrl.name]["mean_power"],
            rec.wall_time_s,
        )
    report = {
        "scenario": to_dict(scenario),
        "num_envs": int(scenario.num_envs if num_envs is None else num_envs),
        "controllers": results,
        "paired_survival": paired_survival_table(recordings),
    }
    if baselines:
        report["baselines"] = {k: str(v) for k, v in baselines.items()}
    table = markdown_table(scenario, results, report["paired_survival"])
    (out / "table.md").write_text(table)
    files["table"] = str(out / "table.md")
    if plots:
        for k, p in write_plots(scenario, recordings, out / "plots").items():
            files[k] = str(p)
    files["metrics"] = str(out / "metrics.json")
    report["files"] = files
    report = _json_safe(report)
    (out / "metrics.json").write_text(json.dumps(report, indent=2))
    return report
