"""Where a low-level policy's force head loses the model-card force figure.

Runs the ``model-card-force`` scenario (flat ground, the training's noise and domain
randomization, random commands, persistent forces up to 50 N with a vertical share up
to 0.3, direction and magnitude re-drawn every 4 s) with ``hac-low`` and splits the
learned force head's error (trunk frame, against the force of the step its history
ends with) by axis, by force magnitude, and by the time since the last re-draw; per
axis it fits ``f_hat = k f`` (``k`` < 1: the head shrinks toward zero) and gives the
correlation. The velocity head's error is split the same way. Only robots that have
not fallen are scored.

Reading it: the vertical component is confounded with the trunk-mass randomization
(Table III: -1 to +3 kg, i.e. -10 to +29 N of weight), so a head can hardly tell a
vertical push from a payload; the first 0.2 s after a re-draw are what a 10-step
(0.2 s) history cannot know yet.

    python -m hybrid_hac.experiments.force_diagnosis --low go1_low --num-envs 64 [--json FILE]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from hybrid_hac.eval.controllers import make_controller
from hybrid_hac.eval.runner import record_controller
from hybrid_hac.eval.scenario import load_scenario

MAGNITUDE_BINS = ((0, 10), (10, 20), (20, 30), (30, 40), (40, 50.01))  # [N]
SINCE_BINS = ((0.0, 0.2), (0.2, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 4.0))  # [s]


def _rmse(e: np.ndarray) -> float:
    """Root of the mean squared NORM of ``e`` [..., 3]."""
    return float(np.sqrt(np.mean(np.sum(e**2, axis=-1)))) if e.size else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--low", default="go1_low")
    ap.add_argument("--num-envs", type=int, default=64)
    ap.add_argument("--json", default=None, help="also write the figures here")
    args = ap.parse_args()

    sc = load_scenario("model-card-force")
    rnd = sc.disturbances.random
    rec = record_controller(sc, make_controller("hac-low", sc, low=args.low), args.num_envs)
    ok = rec.valid & ~rec.failures & (rec.time >= rnd.start)[:, None]
    f_true, v_true = rec.force_body_prev, rec.velocity_body_prev
    e_f = rec.est["force_learned_body"] - f_true
    e_v = rec.est["velocity_learned_body"] - v_true
    mag = np.linalg.norm(f_true, axis=-1)
    since = ((rec.time - rnd.start) % rnd.period)[:, None] * np.ones_like(mag)

    out: dict = {
        "low": args.low,
        "num_robots": int(ok.shape[1]),
        "force_rmse": _rmse(e_f[ok]),
        "force_rmse_per_axis": np.sqrt(np.mean(e_f[ok] ** 2, axis=0)).tolist(),
        "force_bias": np.mean(e_f[ok], axis=0).tolist(),
        "velocity_rmse": _rmse(e_v[ok]),
        "force_fit": [],
        "velocity_fit": [],
    }
    for key, unit, value, bins in (
        ("by_magnitude", "range_N", mag, MAGNITUDE_BINS),
        ("by_time_since_redraw", "range_s", since, SINCE_BINS),
    ):
        out[key] = []
        for lo, hi in bins:
            s = ok & (value >= lo) & (value < hi)
            row = {unit: [lo, hi], "samples": int(s.sum())}
            row.update(force_rmse=_rmse(e_f[s]), velocity_rmse=_rmse(e_v[s]))
            out[key].append(row)
    for key, truth, est in (
        ("force_fit", f_true, rec.est["force_learned_body"]),
        ("velocity_fit", v_true, rec.est["velocity_learned_body"]),
    ):
        for a in range(3):
            x, y = truth[..., a][ok], est[..., a][ok]
            k = float((x * y).sum() / max((x * x).sum(), 1e-12))
            c = float(np.corrcoef(x, y)[0, 1]) if x.std() > 0 and y.std() > 0 else float("nan")
            out[key].append({"axis": "xyz"[a], "gain": k, "correlation": c})

    print(f"{args.low}: {out['num_robots']} robots, force-head RMSE {out['force_rmse']:.2f} N")
    print(
        "  per axis x/y/z [N]: "
        + "/".join(f"{v:.2f}" for v in out["force_rmse_per_axis"])
        + "   bias: "
        + "/".join(f"{v:+.2f}" for v in out["force_bias"])
    )
    for g in out["force_fit"]:
        print(f"  axis {g['axis']}: f_hat = {g['gain']:.3f} f, correlation {g['correlation']:.3f}")
    for key, unit, head, f in (
        ("by_magnitude", "range_N", "|f| [N]   ", ".0f"),
        ("by_time_since_redraw", "range_s", "since re-draw [s]", ".1f"),
    ):
        print(f"  {head:<17s}  samples  force RMSE [N]  velocity RMSE [m/s]")
        for row in out[key]:
            lo, hi = row[unit]
            print(
                f"  {f'{lo:{f}}-{hi:{f}}':<17s} {row['samples']:>8d}  {row['force_rmse']:>14.2f}"
                f"  {row['velocity_rmse']:>19.3f}"
            )
    for g in out["velocity_fit"]:
        print(
            f"  velocity axis {g['axis']}: v_hat = {g['gain']:.3f} v, corr {g['correlation']:.3f}"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
