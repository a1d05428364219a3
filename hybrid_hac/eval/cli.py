"""The ``eval`` and ``demo`` subcommands of ``hybrid-hac``.

Hook: ``hybrid_hac.cli._EXTRA_COMMANDS.append(hybrid_hac.eval.cli.register)``.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
import time
from pathlib import Path

from hybrid_hac.errors import ConfigError

__all__ = ["register"]

log = logging.getLogger(__name__)


def _out(text: str) -> None:
    sys.stdout.write(text + ("" if text.endswith("\n") else "\n"))


def _random_policy(scenario, seed: int = 0):
    """A randomly initialised low-level policy of the default layout (smoke tests)."""
    import torch

    from hybrid_hac.policy.layouts import policy_layout
    from hybrid_hac.rl.train import LowLevelConfig, build_actor_critic

    torch.manual_seed(seed)
    cfg = LowLevelConfig()
    pol = policy_layout()
    crit = cfg.env.critic_layout()
    return build_actor_critic(cfg, (pol.size, crit.size, cfg.env.history_length, 12)).eval()


def _baselines(args: argparse.Namespace) -> dict[str, str]:
    """``--baseline NAME=PATH`` options as ``{NAME: PATH}``."""
    from hybrid_hac.eval.controllers import BASELINE_CHECKPOINTS

    out: dict[str, str] = {}
    for item in getattr(args, "baseline", None) or []:
        name, sep, path = item.partition("=")
        if not sep or name not in BASELINE_CHECKPOINTS or not path:
            raise ConfigError(
                f"--baseline: expected NAME=PATH with NAME one of "
                f"{sorted(BASELINE_CHECKPOINTS)}, got {item!r}"
            )
        out[name] = path
    return out


def _cmd_eval(args: argparse.Namespace) -> int:
    from hybrid_hac.config import replace
    from hybrid_hac.eval.runner import run_scenario
    from hybrid_hac.eval.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    if args.num_threads is not None:
        scenario = replace(scenario, num_threads=args.num_threads)
    controllers: list | None = args.controllers
    if args.random_init:
        from hybrid_hac.eval.controllers import build_controllers

        pol = _random_policy(scenario)
        controllers = build_controllers(
            scenario, controllers, high=args.high, policy=pol, baselines=_baselines(args)
        )
    out = Path(args.out or f"runs/eval/{scenario.name}")
    t0 = time.perf_counter()
    report = run_scenario(
        scenario,
        controllers,
        out,
        num_envs=args.num_envs,
        low=args.low,
        high=args.high,
        plots=not args.no_plots,
        baselines=_baselines(args),
    )
    _out(Path(report["files"]["table"]).read_text())
    _out(f"metrics: {report['files']['metrics']}")
    plots = sorted(v for k, v in report["files"].items() if k.startswith("plot_"))
    if plots:
        _out(f"plots: {Path(plots[0]).parent}/ ({len(plots)} files)")
    _out(f"took {time.perf_counter() - t0:.1f} s")
    return 0


def _cmd_stress(args: argparse.Namespace) -> int:
    from hybrid_hac.eval.scenario import load_scenario
    from hybrid_hac.eval.stress import stress_curve

    name = args.scenario or {"force": "table2-constant", "impulse": "table2-instant"}[args.kind]
    scenario = load_scenario(name)
    out = Path(args.out or f"runs/stress/{scenario.name}")
    t0 = time.perf_counter()
    result = stress_curve(
        scenario,
        args.kind,
        args.bounds,
        args.controllers,
        out,
        num_envs=args.num_envs,
        low=args.low,
        high=args.high,
    )
    _out(Path(result["files"]["table"]).read_text())
    _out(f"curve: {result['files'].get('plot', '(no matplotlib: no plot)')}")
    _out(f"took {time.perf_counter() - t0:.1f} s")
    return 0


@contextlib.contextmanager
def _logged_to_file(logger: str, path: Path):
    """Send ``logger``'s records to ``path`` instead of the console for the block;
    yields a function giving how many were written."""
    lg = logging.getLogger(logger)
    handler = logging.FileHandler(path, mode="w")
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    counter = {"n": 0}

    def count(record) -> bool:
        counter["n"] += 1
        return True

    handler.addFilter(count)
    propagate, level = lg.propagate, lg.level
    lg.addHandler(handler)
    lg.propagate = False
    lg.setLevel(min(logging.INFO, lg.getEffectiveLevel()))  # every mode change, whatever the root's
    try:
        yield lambda: counter["n"]
    finally:
        lg.removeHandler(handler)
        lg.propagate = propagate
        lg.setLevel(level)
        handler.close()


def _cmd_demo(args: argparse.Namespace) -> int:
    from hybrid_hac.errors import CheckpointError
    from hybrid_hac.eval.controllers import make_controller
    from hybrid_hac.eval.runner import run_scenario
    from hybrid_hac.eval.scenario import load_scenario

    t0 = time.perf_counter()
    scenario = load_scenario(args.scenario)
    policy = _random_policy(scenario) if args.random_init else None
    try:
        low_ctrl = make_controller("hac-low", scenario, low=args.low, policy=policy)
    except CheckpointError as exc:
        raise CheckpointError(
            f"{exc}. The demo needs a trained low-level policy (hybrid-hac train low, then "
            "--low runs/low/checkpoint.pt), or --random-init to run an untrained one (it falls)"
        ) from exc
    policy = low_ctrl.policy
    try:
        second = make_controller("hac-hybrid", scenario, high=args.high, policy=policy)
    except ConfigError as exc:
        _out(f"hac-hybrid is not available ({exc}); showing hac-analytic instead")
        second = make_controller("hac-analytic", scenario, policy=policy)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with _logged_to_file("hybrid_hac.compliance", out / "supervisor.log") as count:
        report = run_scenario(scenario, [low_ctrl, second], out, num_envs=args.num_envs)
    _out(Path(report["files"]["table"]).read_text())
    for line in _how_to_read(scenario, report["controllers"], low_ctrl.name, second.name):
        _out(line)
    _out(f"supervisor: {count()} mode changes, logged to {out / 'supervisor.log'}")
    plots = sorted(v for k, v in report["files"].items() if k.startswith("plot_"))
    _out(f"plots written to {out / 'plots'}/: " + ", ".join(Path(p).name for p in plots))
    _out(f"metrics: {report['files']['metrics']}")
    if args.no_video:
        _out("video: skipped (--no-video)")
    else:
        from hybrid_hac.eval.video import render_video

        for c in (low_ctrl, second):
            path, msg = render_video(report["files"][f"series_{c.name}"], out / f"video_{c.name}")
            _out(f"video {c.name}: {path} ({msg})" if path else f"video {c.name}: {msg}")
    _out(f"demo took {time.perf_counter() - t0:.1f} s")
    return 0


def _pct(x) -> str:
    return "-" if x is None else f"{100.0 * x:.0f} %"


def _num(x) -> str:
    return "-" if x is None else f"{x:.1f}"


def _how_to_read(scenario, results: dict, base: str, other: str) -> list[str]:
    """Two lines on how to read the demo's table, with its own figures."""
    a, b = results[base], results[other]
    if scenario.disturbances.leash is not None:
        fa, fb = a.get("interaction_force_rms"), b.get("interaction_force_rms")
        ratio = f" ({fb / fa:.2f} x)" if fa and fb is not None else ""
        ta, tb = a.get("peak_joint_torque"), b.get("peak_joint_torque")
        return [
            f"How to read it: a leash pulls each robot after a walking hand; {base} resists "
            f"the pull, {other} yields to it (the pull becomes a velocity command).",
            f"Interaction force RMS {base} {_num(fa)} N -> {other} {_num(fb)} N{ratio}; "
            f"survival {_pct(a.get('survival_rate'))} -> {_pct(b.get('survival_rate'))}; "
            f"peak joint torque {_num(ta)} -> {_num(tb)} N m.",
        ]
    return [
        f"How to read it: the columns are the controllers on the same seeds; {scenario.name}: "
        f"{scenario.description}.",
        f"Survival {_pct(a.get('survival_rate'))} ({base}) and "
        f"{_pct(b.get('survival_rate'))} ({other}); the rows below it are means over the "
        "robots' first episodes.",
    ]


def register(subparsers) -> None:
    """Add ``eval`` and ``demo`` to the ``hybrid-hac`` subparsers."""
    from hybrid_hac.config import positive_int
    from hybrid_hac.eval.names import CONTROLLER_NAMES, available_scenarios

    p = subparsers.add_parser(
        "eval",
        help="run an evaluation scenario (a shipped name or a TOML file)",
        description="Shipped scenarios: " + ", ".join(available_scenarios()),
    )
    p.add_argument("scenario", help="shipped scenario name or path to a TOML file")
    p.add_argument(
        "--controllers",
        nargs="+",
        metavar="NAME",
        help=f"some of {', '.join(CONTROLLER_NAMES)} or the scenario's variant labels "
        "(default: all the scenario's)",
    )
    p.add_argument("--num-envs", type=positive_int, help="robots (default: the scenario's)")
    p.add_argument("--out", help="output folder (default runs/eval/<scenario>)")
    p.add_argument("--low", help="low-level checkpoint (path or shipped name)")
    p.add_argument("--high", help="high-level checkpoint (path or shipped name)")
    p.add_argument(
        "--baseline",
        action="append",
        metavar="NAME=PATH",
        help="a baseline controller's checkpoint (e.g. dcc=runs/dcc/checkpoint.pt)",
    )
    p.add_argument("--num-threads", type=int, help="MuJoCo threads (0 = all cores)")
    p.add_argument(
        "--random-init", action="store_true", help="untrained low-level policy (smoke test)"
    )
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.set_defaults(func=_cmd_eval)

    p = subparsers.add_parser(
        "stress",
        help="survival against the disturbance bound, per controller (curve, table, PNG)",
    )
    p.add_argument("kind", choices=("force", "impulse"), help="which bound to raise")
    p.add_argument(
        "--scenario",
        help="scenario with a random protocol of that kind (default table2-constant for "
        "force, table2-instant for impulse)",
    )
    p.add_argument(
        "--bounds",
        nargs="+",
        type=float,
        help="increasing bounds [N] or [m/s] (default 50-150 N, 1.5-4 m/s)",
    )
    p.add_argument("--controllers", nargs="+", metavar="NAME", help="default: the scenario's")
    p.add_argument("--num-envs", type=positive_int, help="robots per run (default the scenario's)")
    p.add_argument("--out", help="output folder (default runs/stress/<scenario>)")
    p.add_argument("--low", help="low-level checkpoint (path or shipped name)")
    p.add_argument("--high", help="high-level checkpoint (path or shipped name)")
    p.set_defaults(func=_cmd_stress)

    p = subparsers.add_parser(
        "demo",
        help="a guided walk on a leash: hac-hybrid beside hac-low, table, plots and a video",
    )
    p.add_argument(
        "--scenario",
        default="guided-walk-stop",
        help="shipped scenario name or TOML file (default guided-walk-stop)",
    )
    p.add_argument("--num-envs", type=positive_int, default=2, help="robots (default 2)")
    p.add_argument("--out", default="runs/demo", help="output folder")
    p.add_argument("--low", help="low-level checkpoint (default: shipped go1_low)")
    p.add_argument("--high", help="high-level checkpoint (default: shipped go1_high_b10 if any)")
    p.add_argument("--random-init", action="store_true", help="untrained low-level policy")
    p.add_argument("--no-video", action="store_true", help="do not render a video")
    p.set_defaults(func=_cmd_demo)
