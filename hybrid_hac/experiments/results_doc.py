"""Write the generated blocks of ``docs/results.md`` from the runs of ``benchmarks/results.sh``.

Each block sits between ``<!-- begin generated: NAME -->`` and ``<!-- end generated:
NAME -->`` in the document and is replaced as a whole from the run folder's files
(``metrics.json``, ``stress_<kind>.json``); the text around the blocks is the
document's own. A block whose run is missing is left as it is (and named)::

    python -m hybrid_hac.experiments.results_doc runs/results docs/results.md

Blocks (each starts with the command that produced it):

* ``table2-instant`` and ``table2-constant``: the paper's Table II on flat ground (128
  robots), survival with its Wilson 95 % interval, torque and power beside the paper's
  figures (:data:`PAPER_TABLE2`, constants of the paper), each controller against
  ``hac-low`` and the paired survival;
* ``table2-instant-terrain`` and ``table2-constant-terrain``: the same protocols on the
  training terrains (survival with Wilson 95 % intervals, torque, power, roll, and the
  pairs McNemar's test separates);
* ``compliance`` (the paper's Fig. 6): survival, estimation, the recorded correction and
  its gain per controller, and the fit of the along-force correction against the force
  (:func:`hybrid_hac.experiments.compliance_fit.fit` on the robots whose series the run
  saved) against the law's slope ``1/beta``; the force picture copied to ``img/``;
* ``cable-pulley`` (the paper's Fig. 4): torque, roll, power, survival, the observer's
  error and the correction per controller; the force picture copied to ``img/``;
* ``guided-walk``, ``guided-walk-fast``, ``guided-walk-stop``: the interaction force,
  torque, power and attitude of every controller;
* ``stress-force`` and ``stress-impulse``: the curves' tables, and their pictures;
* ``tracking-ablation`` (the paper's Fig. 5): the four shipped ``go1_low_ablation_*``
  policies pooled over the terrain seeds (``tracking_ablation.py --eval-only --shipped
  --seeds ... --json``, read from ``tracking-ablation/tracking_ablation.json``), the
  paper's ordering counted, and the Fig. 5 picture.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import re
import shutil
from pathlib import Path

__all__ = ["BLOCKS", "PAPER_TABLE2", "render", "update_document"]

log = logging.getLogger(__name__)

BLOCKS = (
    "table2-instant",
    "table2-constant",
    "table2-instant-terrain",
    "table2-constant-terrain",
    "compliance",
    "cable-pulley",
    "guided-walk",
    "guided-walk-fast",
    "guided-walk-stop",
    "stress-force",
    "stress-impulse",
    "tracking-ablation",
)

PAPER_TABLE2 = {
    # The paper's Table II (its Isaac Gym figures): survival (share), mean joint torque
    # (N m, in the range of the sum over the 12 joints), mean power (W).
    "table2-instant": {
        "DCC": (0.79, 29.1, 72.6),
        "PA-LOCO": (0.86, 44.6, 156.3),
        "HAC-Low": (0.89, 32.8, 75.9),
        "HAC": (0.87, 31.0, 81.2),
    },
    "table2-constant": {
        "DCC": (0.62, 31.6, 160.7),
        "PA-LOCO": (0.74, 49.7, 203.3),
        "HAC-Low": (0.85, 42.0, 142.5),
        "HAC": (0.83, 29.1, 149.2),
    },
}
"""The paper's Table II rows per flat-ground protocol: ``{column: (survival, torque,
power)}``."""

ABLATION_JSON = "tracking_ablation.json"
"""The file of the ``tracking-ablation`` run folder the block is read from."""

_GUIDED_ROWS = (
    ("Survival (%)", "survival_rate", 100.0, "{:.0f}"),
    ("Interaction force RMS (N)", "interaction_force_rms", 1.0, "{:.1f}"),
    ("Interaction force peak, mean of robots (N)", "interaction_force_peak_mean", 1.0, "{:.1f}"),
    ("Anchor distance, mean (m)", "anchor_distance_mean", 1.0, "{:.2f}"),
    ("Mean joint torque, per joint (N m)", "mean_joint_torque", 1.0, "{:.2f}"),
    ("Mean joint torque, largest joint (N m)", "mean_max_joint_torque", 1.0, "{:.2f}"),
    ("Peak joint torque (N m)", "peak_joint_torque", 1.0, "{:.1f}"),
    ("Mean power (W)", "mean_power", 1.0, "{:.1f}"),
    ("Roll RMS (deg)", "rms_roll_deg", 1.0, "{:.2f}"),
    ("Pitch RMS (deg)", "rms_pitch_deg", 1.0, "{:.2f}"),
)

_TABLE2_ROWS = (
    ("Mean joint torque, sum of 12 joints (N m)", "mean_total_joint_torque", 1.0, "{:.1f}"),
    ("Mean joint torque, largest joint (N m)", "mean_max_joint_torque", 1.0, "{:.2f}"),
    ("Peak joint torque (N m)", "peak_joint_torque", 1.0, "{:.1f}"),
    ("Mean power (W)", "mean_power", 1.0, "{:.1f}"),
    ("Max abs roll (deg)", "max_abs_roll_deg", 1.0, "{:.1f}"),
)


_COMPLIANCE_ROWS = (  # (label, path in a controller's metrics, scale, format)
    ("Velocity tracking RMSE (m/s)", ("tracking", "lin_vel_rmse"), 1.0, "{:.3f}"),
    ("Force est. RMSE, learned (N)", ("estimation", "learned", "force", "rmse"), 1.0, "{:.1f}"),
    ("Force est. RMSE, observer (N)", ("estimation", "observer", "force", "rmse"), 1.0, "{:.1f}"),
    (
        "Velocity est. RMSE, observer (m/s)",
        ("estimation", "observer", "velocity", "rmse"),
        1.0,
        "{:.3f}",
    ),
    ("Mean residual abs xy (m/s)", ("residual", "mean_abs_xy"), 1.0, "{:.3f}"),
    (
        "Residual gain vs force, through the origin ((m/s)/N)",
        ("residual", "gain_vs_true_force"),
        1.0,
        "{:.3f}",
    ),
    ("Time in the learned mode (%)", ("mode_shares", "learned"), 100.0, "{:.1f}"),
    ("Time on the analytic law (%)", ("mode_shares", "analytic"), 100.0, "{:.1f}"),
)

_CABLE_ROWS = (
    ("Peak joint torque (N m)", ("peak_joint_torque",), 1.0, "{:.1f}"),
    ("Mean joint torque, largest joint (N m)", ("mean_max_joint_torque",), 1.0, "{:.2f}"),
    ("Max abs roll (deg)", ("max_abs_roll_deg",), 1.0, "{:.1f}"),
    ("Mean power (W)", ("mean_power",), 1.0, "{:.1f}"),
    ("Force est. RMSE, observer (N)", ("estimation", "observer", "force", "rmse"), 1.0, "{:.1f}"),
    ("Mean residual abs xy (m/s)", ("residual", "mean_abs_xy"), 1.0, "{:.2f}"),
    ("Mean residual dvx (m/s)", ("residual", "mean_dvx"), 1.0, "{:.2f}"),
    ("Mean residual dvy (m/s)", ("residual", "mean_dvy"), 1.0, "{:.2f}"),
    ("Time in the learned mode (%)", ("mode_shares", "learned"), 100.0, "{:.1f}"),
    ("Time on the analytic law (%)", ("mode_shares", "analytic"), 100.0, "{:.1f}"),
)


def _get(d: dict, path: tuple[str, ...]):
    """``d[path[0]][path[1]]...``, or ``None`` where a key is missing."""
    for k in path:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def _rows(ctrl: dict, names: list[str], spec) -> list[tuple[str, list[str]]]:
    """Table rows of ``spec`` (label, path, scale, format); a row no controller has is
    left out, a missing cell is "-"."""
    rows = []
    for label, path, scale, fmt in spec:
        vals = [_get(ctrl[c], path) for c in names]
        if all(v is None for v in vals):
            continue
        rows.append((label, [_fmt(v, scale, fmt) for v in vals]))
    return rows


def _fmt(v, scale: float, fmt: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return fmt.format(float(v) * scale)


def _table(header: str, names: list[str], rows: list[tuple[str, list[str]]]) -> list[str]:
    out = [f"| {header} | " + " | ".join(names) + " |"]
    out.append("| --- | " + " | ".join("---:" for _ in names) + " |")
    out += [f"| {label} | " + " | ".join(cells) + " |" for label, cells in rows]
    return out


def _header(report: dict, folder: str, name_controllers: bool) -> list[str]:
    """The run's command, robots, length and description (a paragraph); ``--num-envs``
    is named where the run's robots are not the scenario's own."""
    s = report["scenario"]
    n = report.get("num_envs", s.get("num_envs"))
    which = f" --controllers {' '.join(report['controllers'])}" if name_controllers else ""
    if s.get("num_envs") is not None and n != s["num_envs"]:
        which += f" --num-envs {n}"
    for name, path in (report.get("baselines") or {}).items():
        which += f" --baseline {name}={path}"
    return [
        f"`hybrid-hac eval {s['name']}{which} --out {folder}` ({n} robots, "
        f"{s['episode_length']:g} s): {s['description']}.",
        "",
    ]


def _survival_cells(ctrl: dict, names: list[str]) -> list[str]:
    """``rate [low, high]`` in % per controller (Wilson's 95 % interval)."""
    return [
        f"{100 * ctrl[c]['survival_rate']:.1f} [{100 * ctrl[c]['survival_ci95_low']:.1f}, "
        f"{100 * ctrl[c]['survival_ci95_high']:.1f}]"
        if ctrl[c].get("survival_ci95_low") is not None
        else f"{100 * ctrl[c]['survival_rate']:.1f}"
        for c in names
    ]


def _paired(report: dict) -> list[str]:
    """The McNemar table of ``paired_survival`` (no lines when the report has none)."""
    pairs = report.get("paired_survival") or {}
    if not pairs:
        return []
    lines = [
        "",
        "Paired survival (the same robots, terrain and disturbances; McNemar's exact test):",
        "",
        "| Pair | kept by the first only | kept by the second only | p | separated |",
        "| --- | ---: | ---: | ---: | --- |",
    ]
    for k, p in pairs.items():
        sep = "yes" if p["p_value"] < 0.05 else "no"
        lines.append(f"| {k} | {p['only_a']} | {p['only_b']} | {p['p_value']:.3g} | {sep} |")
    return lines


def _copy_picture(src: Path | None, doc_dir: Path, name: str, alt: str) -> list[str]:
    """Copy ``src`` to ``img/name`` beside the document (``runs/`` is not part of the
    repository) and return its Markdown lines; none when ``src`` is missing."""
    if src is None or not src.is_file():
        return []
    img = doc_dir / "img" / name
    img.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, img)
    return ["", f"![{alt}](img/{name})"]


def _run_file(report: dict, folder: Path, key: str, fallback: str) -> Path | None:
    """A file of the run: ``folder/fallback`` if it is there, else the path the report
    recorded under ``files[key]``; ``None`` if neither exists."""
    f = folder / fallback
    if f.is_file():
        return f
    rec = (report.get("files") or {}).get(key)
    return Path(rec) if rec and Path(rec).is_file() else None


def _force_picture(report: dict, folder: str, doc_dir: Path, prefer: str, what: str) -> list[str]:
    """The run's force plot of controller ``prefer`` (else its last one), copied as
    ``img/<what>_force_<controller>.png`` (``-`` in ``what`` read as ``_``)."""
    names = list(report["controllers"])
    who = prefer if prefer in names else (names[-1] if names else None)
    if who is None:
        return []
    src = _run_file(report, Path(folder), f"plot_force_{who}", f"plots/force_{who}.png")
    name = f"{what.replace('-', '_')}_force_{who}.png"
    return _copy_picture(
        src, doc_dir, name, f"{what}: truth, learned and observer force, {who}, robot 0"
    )


def _guided(report: dict, folder: str) -> list[str]:
    ctrl = report["controllers"]
    names = list(ctrl)
    lines = _header(report, folder, name_controllers=False)
    rows = [
        (label, [_fmt(ctrl[c].get(key), scale, fmt) for c in names])
        for label, key, scale, fmt in _GUIDED_ROWS
    ]
    lines += _table("Metric", names, rows)
    base = ctrl.get("hac-low")
    if base and base.get("interaction_force_rms"):
        ratios = []
        for c in names[1:]:
            f = ctrl[c].get("interaction_force_rms")
            t = ctrl[c].get("mean_max_joint_torque")
            if f is None or t is None or not base.get("mean_max_joint_torque"):
                continue
            ratios.append(
                f"{c} {f / base['interaction_force_rms']:.2f} x force, "
                f"{t / base['mean_max_joint_torque']:.2f} x largest-joint torque"
            )
        lines += ["", "Against hac-low: " + "; ".join(ratios) + "."]
    return lines


def _table2(report: dict, folder: str) -> list[str]:
    ctrl = report["controllers"]
    names = list(ctrl)
    lines = _header(report, folder, name_controllers=True)
    rows = [("Survival (%) [95 % interval]", _survival_cells(ctrl, names))]
    rows += [
        (label, [_fmt(ctrl[c].get(key), scale, fmt) for c in names])
        for label, key, scale, fmt in _TABLE2_ROWS
    ]
    lines += _table("Metric", names, rows)
    return lines + _paired(report)


def _table2_flat(report: dict, folder: str, paper: dict) -> list[str]:
    """Table II on flat ground: the paper's columns (``paper``, :data:`PAPER_TABLE2`)
    beside every controller's, each controller's torque and power against ``hac-low``'s,
    and the paired survival."""
    ctrl = report["controllers"]
    names = list(ctrl)
    lines = _header(report, folder, name_controllers=True)
    cols = [f"paper {k}" for k in paper] + names
    pap = list(paper.values())
    blank = ["" for _ in pap]
    rows = [
        (
            "Survival (%) [95 % interval]",
            [f"{100 * p[0]:.0f}" for p in pap] + _survival_cells(ctrl, names),
        ),
        (
            "Mean joint torque, sum of 12 joints (N m)",
            [f"{p[1]:.1f}" for p in pap]
            + [_fmt(ctrl[c].get("mean_total_joint_torque"), 1.0, "{:.1f}") for c in names],
        ),
        (
            "Mean power (W)",
            [f"{p[2]:.1f}" for p in pap]
            + [_fmt(ctrl[c].get("mean_power"), 1.0, "{:.1f}") for c in names],
        ),
    ]
    rows += [
        (label, blank + [_fmt(ctrl[c].get(key), scale, fmt) for c in names])
        for label, key, scale, fmt in _TABLE2_ROWS
        if key not in ("mean_total_joint_torque", "mean_power")
    ]
    lines += _table("Metric", cols, rows)
    ratios = _ratios(ctrl, names, (("mean_total_joint_torque", "torque"), ("mean_power", "power")))
    if ratios:
        lines += ["", f"Against hac-low (sum of the joint torques, power): {ratios}."]
    return lines + _paired(report)


def _law(report: dict) -> dict:
    """The scenario's admittance law (``high_level.law``; older reports kept its keys
    in ``high_level`` itself)."""
    hl = report["scenario"].get("high_level") or {}
    return hl.get("law", hl)


def _series_fit(series: Path, modes: list[str]) -> dict | None:
    """:func:`~hybrid_hac.experiments.compliance_fit.fit` on a run's saved series, with
    the samples of ``compliance_fit.run_fit``: first episode, not the failure step, and
    (for a controller with modes) only the steps in a mode that computed a correction.
    ``None`` when the controller recorded no correction (a low level alone)."""
    import numpy as np

    from hybrid_hac.experiments.compliance_fit import fit

    d = np.load(series)
    res = d["est_residual"]
    if not np.any(np.nan_to_num(res)):
        return None
    valid = d["valid"] & ~d["failures"]
    acting = [i for i, m in enumerate(modes) if m in ("learned", "analytic")]
    if acting and "est_mode" in d:
        valid &= np.isin(d["est_mode"], acting)
    r = fit(res, d["force_body_prev"], d["time"], valid)
    r["robots"] = int(res.shape[1])
    return r


def _survival_table(report: dict, folder: str, spec) -> list[str]:
    """The run's header, then a table: survival with its interval, then ``spec``'s rows
    (:func:`_rows`), one column per controller."""
    ctrl = report["controllers"]
    names = list(ctrl)
    rows = [("Survival (%) [95 % interval]", _survival_cells(ctrl, names))]
    rows += _rows(ctrl, names, spec)
    return _header(report, folder, name_controllers=True) + _table("Metric", names, rows)


def _compliance(report: dict, folder: str, doc_dir: Path) -> list[str]:
    ctrl = report["controllers"]
    names = list(ctrl)
    lines = _survival_table(report, folder, _COMPLIANCE_ROWS)
    law = _law(report)
    beta = law.get("beta")
    fits = {}
    for c in names:
        f = _run_file(report, Path(folder), f"series_{c}", f"series_{c}.npz")
        if f is not None:
            r = _series_fit(f, list(ctrl[c].get("mode_shares") or {}))
            if r is not None:
                fits[c] = r
    if fits and beta:
        robots = sorted({r["robots"] for r in fits.values()})
        lines += [
            "",
            "The fit of the along-force correction on the force magnitude over the steady "
            "windows (`compliance_fit.fit`, on the "
            + "/".join(str(n) for n in robots)
            + " robots whose series the run saved; survival over all robots), against the "
            f"slope of the scenario's law, 1/beta at beta = {beta:g} N s/m "
            f"({law.get('form', 'paper')} form, alpha = {law.get('alpha', float('nan')):g} N"
            + (
                f", bounded at {law['max_correction']:g} m/s"
                if law.get("max_correction") is not None
                else ""
            )
            + "):",
            "",
        ]
        windows = list(next(iter(fits.values())).get("mean_along_by_window") or {})
        head = (
            "| Controller | slope ((m/s)/N) | intercept (m/s) | slope / law | R^2 | "
            + "".join(f"mean along-force correction {w} (m/s) | " for w in windows)
            + "survival (%) |"
        )
        lines += [head, "| --- |" + " ---: |" * (5 + len(windows))]
        for c, r in fits.items():
            mw = r.get("mean_along_by_window") or {}
            cells = [
                _fmt(r["slope"], 1.0, "{:.4f}"),
                _fmt(r["intercept"], 1.0, "{:+.3f}"),
                _fmt(r["slope"] * beta, 1.0, "{:.2f}"),
                _fmt(r["r2"], 1.0, "{:.3f}"),
                *(_fmt(mw.get(w), 1.0, "{:.3f}") for w in windows),
                _fmt(ctrl[c]["survival_rate"], 100.0, "{:.1f}"),
            ]
            lines.append(f"| {c} | " + " | ".join(cells) + " |")
    lines += _force_picture(report, folder, doc_dir, "hac-analytic", "compliance")
    return lines


def _ratios(ctrl: dict, names: list[str], keys: tuple[tuple[str, str], ...]) -> str:
    """``"hac 0.99 x torque, 0.97 x power; ..."``: each controller's metrics ``keys``
    (``(metric, words)``) as multiples of hac-low's; "" without hac-low or its values."""
    base = ctrl.get("hac-low")
    if not base or not all(base.get(k) for k, _ in keys):
        return ""
    parts = [
        f"{c} " + ", ".join(f"{ctrl[c][k] / base[k]:.2f} x {words}" for k, words in keys)
        for c in names
        if c != "hac-low" and all(ctrl[c].get(k) is not None for k, _ in keys)
    ]
    return "; ".join(parts)


def _cable(report: dict, folder: str, doc_dir: Path) -> list[str]:
    ctrl = report["controllers"]
    names = list(ctrl)
    lines = _survival_table(report, folder, _CABLE_ROWS)
    ratios = _ratios(ctrl, names, (("peak_joint_torque", "peak torque"), ("mean_power", "power")))
    if ratios:
        lines += ["", f"Against hac-low: {ratios}."]
    lines += _paired(report)
    lines += _force_picture(report, folder, doc_dir, "hac-hybrid", "cable-pulley")
    return lines


def _ablation_command(args: dict) -> str:
    """The ``tracking_ablation.py`` command line of a run's recorded ``args``."""
    cmd = ["python -m hybrid_hac.experiments.tracking_ablation"]
    if args.get("eval_only"):
        cmd.append("--eval-only")
    if args.get("shipped"):
        cmd.append("--shipped")
    elif args.get("resume_from"):
        cmd.append(f"--resume-from {args['resume_from']}")
    if args.get("init_from"):
        cmd.append(f"--init-from {args['init_from']} --samples {args['samples']}")
    cmd.append(f"--eval-envs {args['eval_envs']}")
    if args.get("seeds"):
        cmd.append("--seeds " + " ".join(str(s) for s in args["seeds"]))
    if args.get("scenario") and args["scenario"] != "tracking-ablation":
        cmd.append(f"--scenario {args['scenario']}")
    for key in ("out", "json", "md", "plot"):
        if args.get(key):
            cmd.append(f"--{key} {args[key]}")
    return "`" + " ".join(cmd) + "`"


def _ablation(result: dict, folder: str, doc_dir: Path) -> list[str]:
    """The pooled table of a ``tracking_ablation.py --json`` result (one seed or
    several), its provenance and the paper's ordering counted seed by seed."""
    from hybrid_hac.experiments.ablation_seeds import pool
    from hybrid_hac.experiments.tracking_ablation import LABELS, VARIANTS

    runs = result["runs"] if "runs" in result else [result]
    args = runs[0].get("args") or result.get("args") or {}
    table, o = pool(runs)
    seeds = [r["seed"] for r in runs]
    first = runs[0]["results"]
    samples = {first[v].get("samples") for v in VARIANTS}
    init = {(first[v].get("init_from") or {}).get("samples") for v in VARIANTS}
    what = (
        "The four shipped policies `go1_low_ablation_<variant>.pt`"
        if args.get("shipped")
        else "The four variants' checkpoints"
    )
    prov = ""
    if len(samples) == 1 and None not in samples:
        (n,) = samples
        prov = f", {n / 1e6:.2f} M samples each"
        if len(init) == 1 and None not in init:
            (k,) = init
            prov += (
                f" (from the full policy's training state at {k / 1e6:.2f} M samples, the "
                f"last {(n - k) / 1e6:.2f} M with the variant's switch on)"
            )
    n_envs = args.get("eval_envs")
    lines = [
        _ablation_command(args) + ":",
        "",
        f"{what}{prov}, `hac-low` on the `{args.get('scenario', 'tracking-ablation')}` "
        f"scenario, {n_envs} robots per variant and seed, seeds "
        + ", ".join(str(s) for s in seeds)
        + ".",
        "",
        *table.splitlines(),
    ]
    if len(runs) > 1:
        label = LABELS
        lines += [
            "",
            f"The paper's ordering (L-P best, both removed worst) by the whole-episode "
            f"tracking RMSE: by the mean over the seeds best {label[o['mean_best']]}, worst "
            f"{label[o['mean_worst']]}; seed by seed L-P is best on {o['seeds_full_best']} of "
            f"{o['seeds']} seeds and w/o both worst on {o['seeds_both_removed_worst']} of "
            f"{o['seeds']}.",
        ]
    else:
        best = min(VARIANTS, key=lambda v: first[v]["tracking"]["lin_vel_rmse"])
        worst = max(VARIANTS, key=lambda v: first[v]["tracking"]["lin_vel_rmse"])
        lines += [
            "",
            f"By the whole-episode tracking RMSE best {LABELS[best]}, worst {LABELS[worst]}.",
        ]
    plot = args.get("plot")
    src = Path(plot) if plot and Path(plot).is_file() else Path(folder) / "fig5.png"
    lines += _copy_picture(
        src,
        doc_dir,
        "fig5_tracking_ablation.png",
        f"Fig. 5: forward velocity and the heads' errors per variant, seed {seeds[0]}",
    )
    return lines


def _stress(result: dict, folder: str, doc_dir: Path) -> list[str]:
    from hybrid_hac.eval.stress import stress_table

    kind = result["kind"]
    names = list(result["controllers"])
    cmd = (
        f"`hybrid-hac stress {kind} --controllers {' '.join(names)} --num-envs "
        f"{result['num_envs']} --out {folder}`"
    )
    lines = [cmd + ":", "", *stress_table(result).strip().splitlines()]
    png = result.get("files", {}).get("plot")
    if png and Path(png).is_file():
        # the picture travels with the document (runs/ is not part of the repository)
        img = doc_dir / "img" / f"stress_{kind}.png"
        img.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(png, img)
        lines += ["", f"![{kind} stress curve](img/{img.name})"]
    return lines


def render(name: str, runs: Path, doc_dir: Path) -> list[str] | None:
    """The lines of block ``name`` from ``runs``, or ``None`` if its run is missing."""
    folder = runs / name
    if name.startswith("stress-"):
        kind = name.split("-", 1)[1]
        f = folder / f"stress_{kind}.json"
        return _stress(json.loads(f.read_text()), str(folder), doc_dir) if f.is_file() else None
    if name == "tracking-ablation":
        f = folder / ABLATION_JSON
        return _ablation(json.loads(f.read_text()), str(folder), doc_dir) if f.is_file() else None
    f = folder / "metrics.json"
    if not f.is_file():
        return None
    report = json.loads(f.read_text())
    if name.startswith("guided-walk"):
        return _guided(report, str(folder))
    if name in PAPER_TABLE2:
        return _table2_flat(report, str(folder), PAPER_TABLE2[name])
    if name == "compliance":
        return _compliance(report, str(folder), doc_dir)
    if name == "cable-pulley":
        return _cable(report, str(folder), doc_dir)
    return _table2(report, str(folder))


def _block_pattern(name: str) -> re.Pattern:
    return re.compile(
        rf"(<!-- begin generated: {re.escape(name)} -->\n)(.*?)(<!-- end generated: "
        rf"{re.escape(name)} -->)",
        re.S,
    )


def replace_block(text: str, name: str, body: str) -> str | None:
    """``text`` with the generated block ``name`` holding ``body`` (a string ending in a
    newline); ``None`` when ``text`` has no such block."""
    pattern = _block_pattern(name)
    if not pattern.search(text):
        return None
    return pattern.sub(lambda m: m.group(1) + body + m.group(3), text)


def generated_block(name: str, body: str) -> str:
    """A new generated block ``name`` holding ``body``."""
    return f"<!-- begin generated: {name} -->\n{body}<!-- end generated: {name} -->\n"


def update_document(runs: str | Path, doc: str | Path) -> dict[str, bool]:
    """Replace every generated block of ``doc`` whose run exists; block -> replaced."""
    doc = Path(doc)
    text = doc.read_text()
    done = {}
    for name in BLOCKS:
        if not _block_pattern(name).search(text):
            done[name] = False
            continue
        lines = render(name, Path(runs), doc.parent)
        if lines is None:
            log.warning("%s: no run under %s; the block is left as it is", name, runs)
            done[name] = False
            continue
        text = replace_block(text, name, "\n".join(lines) + "\n")
        done[name] = True
    doc.write_text(text)
    return done


def main() -> None:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s")
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="?", default="runs/results", help="benchmarks/results.sh's OUT")
    ap.add_argument("doc", nargs="?", default="docs/results.md", help="the document to update")
    args = ap.parse_args()
    done = update_document(args.runs, args.doc)
    for k, v in done.items():
        log.info("%s: %s", k, "written" if v else "left as it is")


if __name__ == "__main__":
    main()
