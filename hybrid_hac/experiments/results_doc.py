"""Write the generated blocks of ``docs/results.md`` from the runs of ``benchmarks/results.sh``.

Each block sits between ``<!-- begin generated: NAME -->`` and ``<!-- end generated:
NAME -->`` in the document and is replaced as a whole from the run folder's files
(``metrics.json``, ``stress_<kind>.json``); the text around the blocks is the
document's own. A block whose run is missing is left as it is (and named)::

    python -m hybrid_hac.experiments.results_doc runs/results docs/results.md

Blocks: ``guided-walk``, ``guided-walk-fast``, ``guided-walk-stop`` (the interaction
force, torque, power and attitude of every controller), ``table2-instant-terrain`` and
``table2-constant-terrain`` (survival with Wilson 95 % intervals, torque, power, roll,
and the pairs McNemar's test separates), ``stress-force`` and ``stress-impulse`` (the
curves' tables, and their pictures copied to ``img/`` beside the document).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import re
import shutil
from pathlib import Path

__all__ = ["BLOCKS", "render", "update_document"]

log = logging.getLogger(__name__)

BLOCKS = (
    "guided-walk",
    "guided-walk-fast",
    "guided-walk-stop",
    "table2-instant-terrain",
    "table2-constant-terrain",
    "stress-force",
    "stress-impulse",
)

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
    """The run's command, robots, length and description (a paragraph)."""
    s = report["scenario"]
    n = report.get("num_envs", s.get("num_envs"))
    which = f" --controllers {' '.join(report['controllers'])}" if name_controllers else ""
    return [
        f"`hybrid-hac eval {s['name']}{which} --out {folder}` ({n} robots, "
        f"{s['episode_length']:g} s): {s['description']}.",
        "",
    ]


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
    rows = [
        (
            "Survival (%) [95 % interval]",
            [
                f"{100 * ctrl[c]['survival_rate']:.1f} [{100 * ctrl[c]['survival_ci95_low']:.1f}, "
                f"{100 * ctrl[c]['survival_ci95_high']:.1f}]"
                for c in names
            ],
        )
    ]
    rows += [
        (label, [_fmt(ctrl[c].get(key), scale, fmt) for c in names])
        for label, key, scale, fmt in _TABLE2_ROWS
    ]
    lines += _table("Metric", names, rows)
    pairs = report.get("paired_survival") or {}
    if pairs:
        lines += [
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
    f = folder / "metrics.json"
    if not f.is_file():
        return None
    report = json.loads(f.read_text())
    if name.startswith("guided-walk"):
        return _guided(report, str(folder))
    return _table2(report, str(folder))


def update_document(runs: str | Path, doc: str | Path) -> dict[str, bool]:
    """Replace every generated block of ``doc`` whose run exists; block -> replaced."""
    doc = Path(doc)
    text = doc.read_text()
    done = {}
    for name in BLOCKS:
        pattern = re.compile(
            rf"(<!-- begin generated: {re.escape(name)} -->\n)(.*?)(<!-- end generated: "
            rf"{re.escape(name)} -->)",
            re.S,
        )
        if not pattern.search(text):
            done[name] = False
            continue
        lines = render(name, Path(runs), doc.parent)
        if lines is None:
            log.warning("%s: no run under %s; the block is left as it is", name, runs)
            done[name] = False
            continue
        body = "\n".join(lines) + "\n"
        text = pattern.sub(lambda m, b=body: m.group(1) + b + m.group(3), text)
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
