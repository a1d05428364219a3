"""Evaluation metrics: pure functions over recorded time series.

Every series is ``[T, N, ...]`` (policy steps, robots). ``valid`` ``[T, N]`` bool marks
the samples that belong to each robot's FIRST episode (:func:`first_episode_mask`):
the environment resets a fallen robot and its later samples are a new episode,
which is not scored. Averages are over valid samples only; a metric with no valid
sample is ``nan``.

Definitions (each used once, by the runner and the report):

* survival rate: share of robots whose first episode ends without a failure (trunk
  contact, tilt, height, non-finite state). Leaving the terrain tile is a time-out,
  not a failure. ``survival_ci95_low`` / ``_high``: Wilson's 95 % score interval for
  the rate (:func:`wilson_interval`; with no failure in n robots the upper bound of the
  failure rate is about 3.8 / n). Two controllers run on the same seeds meet the same
  robots, terrain and disturbances, so their outcomes are paired: :func:`paired_survival`
  compares them with McNemar's exact test on the robots only one of them kept.
* joint torque: per policy step and joint, ``|tau|`` of the motors' output
  (``LocomotionEnv.proprio()['motor_torque']``, within the torque limits) averaged over
  the step's physics samples (5 ms). ``mean_joint_torque`` [N m] is the mean of that
  over time, robots AND joints (the literal "mean joint torque");
  ``mean_max_joint_torque`` the mean over time and robots of the largest joint's;
  ``mean_total_joint_torque`` the mean of the sum over the 12 joints. The paper's Table
  II values (29-50 N m for a 12 kg Go1, whose standing joint torques are a few N m each)
  are in the range of the sum, not of the per-joint mean; the report gives all three.
  ``peak_joint_torque`` is the largest ``|tau|`` of any joint at any physics sample (the
  cable-pulley metric).
* power [W]: mechanical power at the joints, ``sum_j |tau_j dq_j|`` (absolute: a
  motor spends energy braking too), averaged over physics samples;
  ``mean_positive_power`` uses ``sum_j max(tau_j dq_j, 0)``.
* roll, pitch [deg]: ZYX Euler angles of the trunk (world <- trunk); ``rms_*_deg`` the
  root mean square over valid samples.
* interaction (a leash, :class:`~hybrid_hac.sim.disturbances.Leash`): ``|F|`` of the
  leash's pull [N] over the valid samples from the anchor's start on:
  ``interaction_force_rms`` = ``sqrt(mean |F|^2)``, ``interaction_force_peak`` the
  largest of any robot, ``interaction_force_peak_mean`` the mean of each robot's
  largest; ``anchor_distance_mean`` / ``_max`` [m] the trunk-to-anchor distance.
* velocity tracking RMSE: ``sqrt(mean |v_xy - c_xy|^2)`` [m/s] of the trunk-frame
  horizontal velocity against the command, and ``sqrt(mean (w_z - c_wz)^2)``
  [rad/s]; per phase when the scenario has phases.
* estimation RMSE: ``sqrt(mean |x_hat - x|^2)`` over the 3 components (trunk frame),
  over valid samples where the estimate is finite (``nan`` marks "no estimate").
* residual command: statistics of ``a'`` (whether fed back or only recorded).
* mode shares: share of valid samples in each supervisor mode.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "compliance_gain",
    "estimation_rmse",
    "settled_mask",
    "first_episode_mask",
    "masked_mean",
    "paired_survival",
    "survived",
    "wilson_interval",
    "mode_shares",
    "power_metrics",
    "residual_metrics",
    "roll_pitch",
    "attitude_metrics",
    "interaction_metrics",
    "survival_rate",
    "torque_metrics",
    "tracking_rmse",
]


def masked_mean(x: np.ndarray, mask: np.ndarray) -> float:
    """Mean of ``x`` [T, N, ...] over the ``mask`` [T, N] samples (all trailing
    components count); ``nan`` when the mask is empty."""
    x = np.asarray(x, float)
    m = np.broadcast_to(np.asarray(mask, bool).reshape(mask.shape + (1,) * (x.ndim - 2)), x.shape)
    if not m.any():
        return float("nan")
    return float(x[m].mean())


def first_episode_mask(done: np.ndarray) -> np.ndarray:
    """``[T, N]`` bool: step t is in robot n's first episode (no ``done`` before t).

    Args:
        done: ``[T, N]`` bool, True at the step an episode ended (failure or time-out).
    """
    done = np.asarray(done, bool)
    ended_before = np.cumsum(done, axis=0) - done > 0
    return ~ended_before


def survived(failures: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``[N]`` bool: robot n's first episode ended without a failure.

    Args:
        failures: ``[T, N]`` bool, True at the step a robot failed.
        valid: ``[T, N]`` first-episode mask.
    """
    return ~(np.asarray(failures, bool) & np.asarray(valid, bool)).any(axis=0)


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson's score interval for a proportion (95 % for the default ``z``).

    Unlike the normal approximation it stays inside [0, 1] and is not empty at 0 or n
    successes: for n = 128 and no failure the survival interval is [97.1 %, 100 %].

    Args:
        successes: k, 0 <= k <= n.
        n: trials, >= 1 (0 gives ``(nan, nan)``).
        z: standard-normal quantile of the two-sided level.
    """
    if n <= 0:
        return float("nan"), float("nan")
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * np.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    lo, hi = max(0.0, centre - half), min(1.0, centre + half)
    # at k = 0 or k = n one end is exact (0 or 1): keep it so, not 1 - 1e-16
    return (0.0 if successes == 0 else float(lo)), (1.0 if successes == n else float(hi))


def paired_survival(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """Compare two controllers' per-robot survival on the same robots (McNemar, exact).

    Args:
        a, b: ``[N]`` bool, :func:`survived` of each controller on the same seeds.

    Returns:
        ``only_a`` (robots that a kept and b lost), ``only_b``, ``difference`` (survival
        of a minus b) and ``p_value``: two-sided exact binomial test of ``only_a``
        against ``only_a + only_b`` draws at 1/2 (1.0 when both are 0). A p-value
        below 0.05 separates the two.
    """
    a = np.asarray(a, bool)
    b = np.asarray(b, bool)
    if a.shape != b.shape:
        raise ValueError(f"paired_survival: expected the same robots, got {a.shape} and {b.shape}")
    only_a = int((a & ~b).sum())
    only_b = int((b & ~a).sum())
    m = only_a + only_b
    if m == 0:
        p = 1.0
    else:
        from math import comb

        k = min(only_a, only_b)
        tail = sum(comb(m, i) for i in range(k + 1)) / 2.0**m
        p = min(1.0, 2.0 * tail)
    return {
        "only_a": only_a,
        "only_b": only_b,
        "difference": float(a.mean() - b.mean()) if len(a) else float("nan"),
        "p_value": float(p),
    }


def survival_rate(failures: np.ndarray, valid: np.ndarray) -> float:
    """Share of robots without a failure in their first episode.

    Args:
        failures: ``[T, N]`` bool, True at the step a robot failed.
        valid: ``[T, N]`` first-episode mask.
    """
    return float(survived(failures, valid).mean())


def torque_metrics(
    tau_abs_mean: np.ndarray, tau_abs_max: np.ndarray, valid: np.ndarray
) -> dict[str, float]:
    """Joint-torque metrics (see the module docstring) [N m].

    Args:
        tau_abs_mean: ``[T, N, J]`` per step and joint, mean over physics samples of |tau|.
        tau_abs_max: ``[T, N, J]`` per step and joint, max over physics samples of |tau|.
        valid: ``[T, N]``.
    """
    tau_abs_mean = np.asarray(tau_abs_mean, float)
    tau_abs_max = np.asarray(tau_abs_max, float)
    valid = np.asarray(valid, bool)
    per_robot_peak = np.where(valid[..., None], tau_abs_max, -np.inf).max(axis=(0, 2))
    seen = valid.any(axis=0)
    return {
        "mean_joint_torque": masked_mean(tau_abs_mean, valid),
        "mean_max_joint_torque": masked_mean(tau_abs_mean.max(axis=-1), valid),
        "mean_total_joint_torque": masked_mean(tau_abs_mean.sum(axis=-1), valid),
        "peak_joint_torque": float(per_robot_peak[seen].max()) if seen.any() else float("nan"),
        "mean_peak_joint_torque": float(per_robot_peak[seen].mean())
        if seen.any()
        else float("nan"),
    }


def power_metrics(
    power_abs: np.ndarray, power_positive: np.ndarray, valid: np.ndarray
) -> dict[str, float]:
    """Mechanical-power metrics [W].

    Args:
        power_abs: ``[T, N]`` per step, mean over physics samples of ``sum_j |tau_j dq_j|``.
        power_positive: ``[T, N]`` the same with ``sum_j max(tau_j dq_j, 0)``.
        valid: ``[T, N]``.
    """
    valid = np.asarray(valid, bool)
    p = np.asarray(power_abs, float)
    return {
        "mean_power": masked_mean(p, valid),
        "mean_positive_power": masked_mean(power_positive, valid),
        "peak_power": float(p[valid].max()) if valid.any() else float("nan"),
    }


def roll_pitch(quat_wxyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch [rad] (ZYX Euler angles) of unit quaternions ``[..., 4]`` (w, x, y, z)."""
    q = np.asarray(quat_wxyz, float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    return roll, pitch


def attitude_metrics(quat_wxyz: np.ndarray, valid: np.ndarray) -> dict[str, float]:
    """Max and mean of |roll| and |pitch| [deg] over valid samples.

    Args:
        quat_wxyz: ``[T, N, 4]`` trunk orientation.
        valid: ``[T, N]``.
    """
    valid = np.asarray(valid, bool)
    roll, pitch = roll_pitch(quat_wxyz)
    out = {}
    for name, a in (("roll", roll), ("pitch", pitch)):
        deg = np.degrees(np.abs(a))
        out[f"max_abs_{name}_deg"] = float(deg[valid].max()) if valid.any() else float("nan")
        out[f"mean_abs_{name}_deg"] = masked_mean(deg, valid)
        ms = masked_mean(deg**2, valid)
        out[f"rms_{name}_deg"] = float(np.sqrt(ms)) if np.isfinite(ms) else float("nan")
    return out


def interaction_metrics(
    force_world: np.ndarray, distance: np.ndarray, valid: np.ndarray
) -> dict[str, float]:
    """Interaction-force metrics of a leash (see the module docstring).

    Args:
        force_world: ``[T, N, 3]`` the leash's pull [N].
        distance: ``[T, N]`` trunk-to-anchor distance [m].
        valid: ``[T, N]`` the samples to score (first episode, anchor started).
    """
    valid = np.asarray(valid, bool)
    mag = np.linalg.norm(np.asarray(force_world, float), axis=-1)  # [T, N]
    seen = valid.any(axis=0)
    if not seen.any():
        nan = float("nan")
        return dict.fromkeys(
            (
                "interaction_force_rms",
                "interaction_force_peak",
                "interaction_force_peak_mean",
                "anchor_distance_mean",
                "anchor_distance_max",
            ),
            nan,
        )
    peak = np.where(valid, mag, -np.inf).max(axis=0)[seen]  # each robot's largest [N]
    dist = np.asarray(distance, float)
    return {
        "interaction_force_rms": float(np.sqrt(masked_mean(mag**2, valid))),
        "interaction_force_peak": float(peak.max()),
        "interaction_force_peak_mean": float(peak.mean()),
        "anchor_distance_mean": masked_mean(dist, valid),
        "anchor_distance_max": float(dist[valid].max()),
    }


def tracking_rmse(
    velocity_body: np.ndarray,
    yaw_rate: np.ndarray,
    command: np.ndarray,
    valid: np.ndarray,
) -> dict[str, float]:
    """Velocity-tracking RMSE.

    Args:
        velocity_body: ``[T, N, 3]`` trunk linear velocity, trunk frame [m/s].
        yaw_rate: ``[T, N]`` trunk angular velocity about its z axis [rad/s].
        command: ``[T, N, 3]`` ``[vx, vy, wz]`` the robot should follow.
        valid: ``[T, N]`` (restrict it to a phase for per-phase values).

    Returns:
        ``lin_vel_rmse`` [m/s] (horizontal: both components), ``vx_rmse`` [m/s]
        (forward component alone) and ``yaw_rate_rmse`` [rad/s].
    """
    v = np.asarray(velocity_body, float)
    c = np.asarray(command, float)
    e_lin = np.sum((v[..., :2] - c[..., :2]) ** 2, axis=-1)
    e_vx = (v[..., 0] - c[..., 0]) ** 2
    e_yaw = (np.asarray(yaw_rate, float) - c[..., 2]) ** 2
    return {
        "lin_vel_rmse": float(np.sqrt(masked_mean(e_lin, valid))),
        "vx_rmse": float(np.sqrt(masked_mean(e_vx, valid))),
        "yaw_rate_rmse": float(np.sqrt(masked_mean(e_yaw, valid))),
    }


def estimation_rmse(estimate: np.ndarray, truth: np.ndarray, valid: np.ndarray) -> dict[str, float]:
    """RMSE of a vector estimate against the truth.

    Args:
        estimate: ``[T, N, 3]``; non-finite rows mean "no estimate" and are skipped.
        truth: ``[T, N, 3]`` same frame and units.
        valid: ``[T, N]``.

    Returns:
        ``rmse`` (``sqrt(mean |e|^2)``, the norm of the 3D error), ``rmse_xy``
        (horizontal components only), per axis ``rmse_x``, ``rmse_y``, ``rmse_z`` and
        the mean absolute errors ``mae_x``, ``mae_y``, ``mae_z``, and ``coverage``
        (share of valid samples with an estimate).
    """
    est = np.asarray(estimate, float)
    tru = np.asarray(truth, float)
    valid = np.asarray(valid, bool)
    have = valid & np.isfinite(est).all(axis=-1)
    err = est - tru
    out = {
        "rmse": float(np.sqrt(masked_mean(np.sum(err**2, axis=-1), have))),
        "rmse_xy": float(np.sqrt(masked_mean(np.sum(err[..., :2] ** 2, axis=-1), have))),
    }
    for i, axis in enumerate("xyz"):
        out[f"rmse_{axis}"] = float(np.sqrt(masked_mean(err[..., i] ** 2, have)))
        out[f"mae_{axis}"] = masked_mean(np.abs(err[..., i]), have)
    out["coverage"] = float(have.sum() / valid.sum()) if valid.any() else float("nan")
    return out


def settled_mask(
    force_world: np.ndarray, dt: float, settle_s: float = 0.3, jump: float = 0.5
) -> np.ndarray:
    """The estimation samples outside the ``settle_s`` after each change of the force.

    A change is a step whose true force differs from the step before by more than
    ``jump`` [N] in norm (a re-drawn or switched force; a force that drifts by less per
    step is not one); the first step of the run counts as one. Estimates at step t
    describe step t - 1 (the ``*_prev`` truths of a recording), so sample t is settled
    when step t - 1 began at least ``settle_s`` after the last change.

    Args:
        force_world: ``[T, N, 3]`` the true force during each step [N].
        dt: [s] policy period.

    Returns:
        ``[T, N]`` bool (sample 0 is never settled).
    """
    f = np.asarray(force_world, float)
    T, N = f.shape[:2]
    changed = np.zeros((T, N), bool)
    changed[0] = True
    if T > 1:
        changed[1:] = np.linalg.norm(np.diff(f, axis=0), axis=-1) > jump
    idx = np.where(changed, np.arange(T)[:, None], 0)
    last = np.maximum.accumulate(idx, axis=0)  # [T, N] the last change at or before k
    out = np.zeros((T, N), bool)
    out[1:] = (np.arange(T - 1)[:, None] - last[:-1]) * dt >= settle_s - 1e-9
    return out


def residual_metrics(
    residual: np.ndarray, valid: np.ndarray, tol: float = 1e-6
) -> dict[str, float]:
    """Statistics of the residual command ``a' = [dvx, dvy, dwz]``.

    Args:
        residual: ``[T, N, 3]`` [m/s, m/s, rad/s].
        valid: ``[T, N]``.
        tol: |a'_xy| above which the residual counts as active [m/s].

    Returns:
        ``mean_abs_xy`` and ``max_abs_xy`` of |a'_xy| [m/s], ``mean_dvx``, ``mean_dvy``,
        ``mean_dwz``, ``std_abs_xy``, ``active_share`` (share with |a'_xy| > tol).
    """
    r = np.asarray(residual, float)
    valid = np.asarray(valid, bool)
    mag = np.linalg.norm(r[..., :2], axis=-1)
    any_valid = valid.any()
    return {
        "mean_abs_xy": masked_mean(mag, valid),
        "max_abs_xy": float(mag[valid].max()) if any_valid else float("nan"),
        "std_abs_xy": float(mag[valid].std()) if any_valid else float("nan"),
        "mean_dvx": masked_mean(r[..., 0], valid),
        "mean_dvy": masked_mean(r[..., 1], valid),
        "mean_dwz": masked_mean(r[..., 2], valid),
        "active_share": masked_mean((mag > tol).astype(float), valid),
    }


def compliance_gain(residual: np.ndarray, force_body: np.ndarray, valid: np.ndarray) -> float:
    """Least-squares slope ``k`` of ``a'_xy ~ k f_xy`` through the origin [(m/s)/N]: one
    number for how much the controller yields per newton.

    It is ``1/beta`` only for a law without a threshold. With ``alpha > 0`` the dead
    zone pulls it below: for the continuous law at (10, 10) over equal time at 15 N
    and 30 N it is ``(0.5 * 15 + 2 * 30) / (15**2 + 30**2) = 0.06``, not 0.1. The
    slope of the law above its threshold is the fit with an intercept over the
    steady parts (``hybrid_hac/experiments/compliance_fit.py``).

    Args:
        residual: ``[T, N, 3]``.
        force_body: ``[T, N, 3]`` true external force, trunk frame [N].
        valid: ``[T, N]``.
    """
    r = np.asarray(residual, float)[..., :2]
    f = np.asarray(force_body, float)[..., :2]
    m = np.asarray(valid, bool) & np.isfinite(r).all(-1)
    ff = float(np.sum(f[m] ** 2))
    if ff <= 0:
        return float("nan")
    return float(np.sum(r[m] * f[m]) / ff)


def mode_shares(mode: np.ndarray, names: tuple[str, ...], valid: np.ndarray) -> dict[str, float]:
    """Share of valid samples in each mode.

    Args:
        mode: ``[T, N]`` int, an index into ``names`` (negative: no mode).
        names: the mode names.
        valid: ``[T, N]``.
    """
    mode = np.asarray(mode)
    valid = np.asarray(valid, bool)
    total = valid.sum()
    if total == 0:
        return {n: float("nan") for n in names}
    return {n: float(((mode == i) & valid).sum() / total) for i, n in enumerate(names)}
