"""Report of an evaluation run: the Table II-style Markdown table and the plots."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from hybrid_hac.eval.scenario import Scenario

__all__ = ["TABLE_ROWS", "markdown_table", "write_plots"]

log = logging.getLogger(__name__)

TABLE_ROWS: tuple[tuple[str, str, float, str], ...] = (
    ("Survival rate (%)", "survival_rate", 100.0, "{:.1f}"),
    ("Survival 95 % interval, low (%)", "survival_ci95_low", 100.0, "{:.1f}"),
    ("Survival 95 % interval, high (%)", "survival_ci95_high", 100.0, "{:.1f}"),
    ("Interaction force RMS (N)", "interaction_force_rms", 1.0, "{:.1f}"),
    ("Interaction force peak, largest (N)", "interaction_force_peak", 1.0, "{:.1f}"),
    ("Interaction force peak, mean of robots (N)", "interaction_force_peak_mean", 1.0, "{:.1f}"),
    ("Anchor distance, mean (m)", "anchor_distance_mean", 1.0, "{:.2f}"),
    ("Anchor distance, max (m)", "anchor_distance_max", 1.0, "{:.2f}"),
    ("Mean joint torque, per joint (Nm)", "mean_joint_torque", 1.0, "{:.2f}"),
    ("Mean joint torque, largest joint (Nm)", "mean_max_joint_torque", 1.0, "{:.2f}"),
    ("Mean joint torque, sum of 12 joints (Nm)", "mean_total_joint_torque", 1.0, "{:.1f}"),
    ("Peak joint torque (Nm)", "peak_joint_torque", 1.0, "{:.1f}"),
    ("Mean robot power, sum of abs(tau dq) (W)", "mean_power", 1.0, "{:.1f}"),
    ("Mean positive power (W)", "mean_positive_power", 1.0, "{:.1f}"),
    ("Max abs roll (deg)", "max_abs_roll_deg", 1.0, "{:.1f}"),
    ("Max abs pitch (deg)", "max_abs_pitch_deg", 1.0, "{:.1f}"),
    ("Roll RMS (deg)", "rms_roll_deg", 1.0, "{:.2f}"),
    ("Pitch RMS (deg)", "rms_pitch_deg", 1.0, "{:.2f}"),
    ("Velocity tracking RMSE (m/s)", "tracking.lin_vel_rmse", 1.0, "{:.3f}"),
    ("Yaw-rate tracking RMSE (rad/s)", "tracking.yaw_rate_rmse", 1.0, "{:.3f}"),
    ("Force est. RMSE, learned (N)", "estimation.learned.force.rmse", 1.0, "{:.1f}"),
    ("Force est. RMSE, observer (N)", "estimation.observer.force.rmse", 1.0, "{:.1f}"),
    ("Force est. RMSE, horizontal, learned (N)", "estimation.learned.force.rmse_xy", 1.0, "{:.1f}"),
    (
        "Force est. RMSE, horizontal, observer (N)",
        "estimation.observer.force.rmse_xy",
        1.0,
        "{:.1f}",
    ),
    ("Force est. RMSE, fused (N)", "estimation.fused.force.rmse", 1.0, "{:.1f}"),
    ("Force est. RMSE, horizontal, fused (N)", "estimation.fused.force.rmse_xy", 1.0, "{:.1f}"),
    ("Velocity est. RMSE, learned (m/s)", "estimation.learned.velocity.rmse", 1.0, "{:.3f}"),
    ("Velocity est. RMSE, observer (m/s)", "estimation.observer.velocity.rmse", 1.0, "{:.3f}"),
    ("Mean residual abs xy (m/s)", "residual.mean_abs_xy", 1.0, "{:.3f}"),
    ("Residual gain vs force ((m/s)/N)", "residual.gain_vs_true_force", 1.0, "{:.4f}"),
)
"""(row label, dotted metric key, scale, format) of :func:`markdown_table`."""


def _get(d: dict, key: str):
    for part in key.split("."):
        if not isinstance(d, dict) or part not in d:
            return None
        d = d[part]
    return d


def _fmt(v, scale: float, fmt: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return fmt.format(float(v) * scale)


def markdown_table(
    scenario: Scenario, results: dict[str, dict], pairs: dict[str, dict] | None = None
) -> str:
    """The metrics as a Markdown table laid out like the paper's Table II.

    Args:
        scenario: gives the title.
        results: controller name -> :func:`~hybrid_hac.eval.runner.score` output.
        pairs: ``"a vs b"`` -> :func:`~hybrid_hac.eval.metrics.paired_survival`; the
            pairs where some robot was kept by one controller only are listed under
            the table.
    """
    names = list(results)
    n = next(iter(results.values()))["num_robots"] if results else 0
    lines = [
        f"**{scenario.name}** ({n} robots, {scenario.episode_length:g} s): {scenario.description}",
        "",
        "| Metrics | " + " | ".join(names) + " |",
        "| --- | " + " | ".join("---:" for _ in names) + " |",
    ]
    for label, key, scale, fmt in TABLE_ROWS:
        vals = [_get(results[c], key) for c in names]
        if all(v is None or (isinstance(v, float) and not math.isfinite(v)) for v in vals):
            continue
        lines.append(f"| {label} | " + " | ".join(_fmt(v, scale, fmt) for v in vals) + " |")
    modes = sorted({m for c in names for m in (results[c].get("mode_shares") or {})})
    for m in modes:
        vals = [(results[c].get("mode_shares") or {}).get(m) for c in names]
        lines.append(
            f"| Time in mode {m} (%) | " + " | ".join(_fmt(v, 100.0, "{:.1f}") for v in vals) + " |"
        )
    phases = [results[c].get("phases") or [] for c in names]
    if phases and len(phases[0]) > 1:
        lines += ["", "Velocity tracking RMSE per phase (m/s):", ""]
        lines.append("| Phase | " + " | ".join(names) + " |")
        lines.append("| --- | " + " | ".join("---:" for _ in names) + " |")
        for k, ph in enumerate(phases[0]):
            vals = [p[k]["lin_vel_rmse"] if k < len(p) else None for p in phases]
            label = f"{ph['start']:g}-{ph['end']:g} s"
            lines.append(f"| {label} | " + " | ".join(_fmt(v, 1.0, "{:.3f}") for v in vals) + " |")
    differing = {k: p for k, p in (pairs or {}).items() if p["only_a"] + p["only_b"] > 0}
    if differing:
        lines += [
            "",
            "Survival, paired (same robots; McNemar's exact test, p < 0.05 separates):",
            "",
            "| Pair | kept by the first only | kept by the second only | p |",
            "| --- | ---: | ---: | ---: |",
        ]
        for k, p in differing.items():
            lines.append(f"| {k} | {p['only_a']} | {p['only_b']} | {p['p_value']:.3g} |")
    return "\n".join(lines) + "\n"


def write_plots(
    scenario: Scenario, recordings: dict, out_dir: str | Path, robot: int = 0
) -> dict[str, Path]:
    """PNG plots of robot ``robot`` (matplotlib, Agg backend).

    * ``force_<controller>.png``: true trunk-frame force vs the learned and the
      observer's estimates, x/y/z;
    * ``tracking.png``: scheduled command, command seen (with residual) and velocity;
    * ``torque_power.png``: largest joint |tau| and mechanical power.

    Returns:
        plot name -> path. Without matplotlib: nothing (logged).
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        log.warning("matplotlib is not installed: no plots (pip install matplotlib)")
        return {}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    for name, rec in recordings.items():
        t = rec.time
        v = rec.valid[:, robot]
        fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)

        def mask(x, v=v):
            return np.where(v, x, np.nan)

        for j, ax in enumerate(axes):
            ax.plot(t, mask(rec.force_body_prev[:, robot, j]), "k", lw=1.5, label="truth")
            ax.plot(t, mask(rec.est["force_learned_body"][:, robot, j]), lw=1, label="learned")
            ax.plot(t, mask(rec.est["force_observer_body"][:, robot, j]), lw=1, label="observer")
            fused = rec.est.get("force_fused_body")
            if fused is not None and np.isfinite(fused[:, robot, j]).any():
                ax.plot(t, mask(fused[:, robot, j]), lw=1, ls="--", label="fused")
            ax.set_ylabel(f"f_{'xyz'[j]} body [N]")
            ax.grid(alpha=0.3)
        axes[0].legend(loc="upper left", fontsize=8)
        axes[0].set_title(f"{scenario.name}: external force on the trunk, {name}, robot {robot}")
        axes[-1].set_xlabel("time [s]")
        p = out / f"force_{name}.png"
        fig.tight_layout()
        fig.savefig(p, dpi=100)
        plt.close(fig)
        files[f"plot_force_{name}"] = p

    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    labels = ("v_x [m/s]", "v_y [m/s]", "w_z [rad/s]")
    for k, (name, rec) in enumerate(recordings.items()):
        v = rec.valid[:, robot]

        def mask(x, v=v):
            return np.where(v, x, np.nan)

        color = f"C{k}"
        for j, ax in enumerate(axes):
            actual = rec.velocity_body[:, robot, j] if j < 2 else rec.yaw_rate[:, robot]
            ax.plot(rec.time, mask(actual), color=color, lw=1, label=f"{name}")
            ax.plot(rec.time, mask(rec.command_seen[:, robot, j]), color=color, lw=1, ls="--")
            if k == 0:
                ax.plot(rec.time, rec.command[:, robot, j], "k:", lw=1.2, label="command")
            ax.set_ylabel(labels[j])
            ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", fontsize=8)
    axes[0].set_title(f"{scenario.name}: velocity (solid), command seen (dashed), robot {robot}")
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    p = out / "tracking.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    files["plot_tracking"] = p

    fig, axes = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    for name, rec in recordings.items():
        v = rec.valid[:, robot]
        axes[0].plot(
            rec.time, np.where(v, rec.tau_abs_max[:, robot].max(-1), np.nan), lw=1, label=name
        )
        axes[1].plot(rec.time, np.where(v, rec.power_abs[:, robot], np.nan), lw=1, label=name)
    axes[0].set_ylabel("max joint |tau| [N m]")
    axes[1].set_ylabel("power sum|tau dq| [W]")
    axes[1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", fontsize=8)
    axes[0].set_title(f"{scenario.name}: joint torque and mechanical power, robot {robot}")
    fig.tight_layout()
    p = out / "torque_power.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    files["plot_torque_power"] = p
    return files
