"""The ``hybrid-hac`` command line.

Each subcommand is a small function taking the parsed arguments; subcommands are
registered in :func:`build_parser` only once they work.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys

from hybrid_hac.config import positive_int

__all__ = ["build_parser", "main"]

log = logging.getLogger("hybrid_hac")


def _cmd_robot(args: argparse.Namespace) -> int:
    from hybrid_hac.robot import load_robot

    robot = load_robot(args.name)
    sys.stdout.write(robot.summary() + "\n")
    return 0


def _load_toml(path: str | None) -> dict:
    """A ``--config`` file: a TOML path, or the name of a shipped preset
    (:func:`hybrid_hac.rl.presets.preset_path`)."""
    if path is None:
        return {}
    import tomllib
    from pathlib import Path

    from hybrid_hac.errors import ConfigError

    p = Path(path)
    if not p.exists():
        from hybrid_hac.rl.presets import available_presets, preset_path

        if path not in available_presets():
            raise ConfigError(
                f"--config: no file {path!r} and no preset of that name; presets: "
                f"{', '.join(available_presets())}"
            )
        p = preset_path(path)
    try:
        with p.open("rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"--config {path}: not valid TOML: {exc}") from exc


def _log_checkpoint(path) -> None:
    """Name the run's checkpoint once: on rank 0 of a distributed run (``RANK``, set by
    ``torchrun``), which is the rank that wrote it."""
    import os

    if os.environ.get("RANK", "0") == "0":
        log.info("checkpoint: %s", path)


def _given(**values) -> dict:
    """The command-line overrides that were given (not None)."""
    return {k: v for k, v in values.items() if v is not None}


def _assignments(args: argparse.Namespace) -> dict:
    """The ``--set KEY=VALUE`` options as ``{dotted key: value}``."""
    from hybrid_hac.config import parse_assignment

    return dict(parse_assignment(a) for a in args.set or [])


def _add_set_option(p: argparse.ArgumentParser, example: str) -> None:
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="set a dotted config field, also on --resume (the checkpoint's config wins "
        f"otherwise), e.g. {example}; repeatable",
    )


def _cmd_train_low(args: argparse.Namespace) -> int:
    from hybrid_hac.config import from_dict, replace
    from hybrid_hac.rl.train import LowLevelConfig, train_low

    cfg = from_dict(LowLevelConfig, _load_toml(args.config))
    changes = _given(
        total_samples=args.samples,
        ablation=args.ablation,
        seed=args.seed,
        max_wall_time_s=args.max_wall_time,
    )
    env_changes = _given(num_envs=args.num_envs, backend=args.backend, warp_device=args.warp_device)
    if env_changes:
        changes["env"] = replace(cfg.env, **env_changes)
    cfg = replace(cfg, **changes)
    ppo = _given(num_learning_epochs=args.epochs, estimator_learning_rate=args.estimator_lr)
    sets = _assignments(args)
    sets.update({f"ppo.{k}": v for k, v in ppo.items()})
    path = train_low(
        cfg,
        args.out,
        resume=args.resume,
        progress=not args.no_progress,
        overrides=sets or None,
        init_from=args.init_from,
    )
    _log_checkpoint(path)
    return 0


def _cmd_train_paloco(args: argparse.Namespace) -> int:
    from hybrid_hac.config import from_dict, replace
    from hybrid_hac.rl.paloco_train import PaLocoTrainConfig, train_paloco

    cfg = from_dict(PaLocoTrainConfig, _load_toml(args.config))
    changes = _given(
        stage=args.paloco_stage,
        budget=args.budget,
        seed=args.seed,
        max_wall_time_s=args.max_wall_time,
    )
    if args.num_envs is not None:
        changes["env"] = replace(cfg.env, num_envs=args.num_envs)
    cfg = replace(cfg, **changes)
    path = train_paloco(
        cfg,
        args.out,
        resume=args.resume,
        init_from=args.init_from,
        progress=not args.no_progress,
        overrides=_assignments(args) or None,
        expect_stage=args.paloco_stage,
    )
    _log_checkpoint(path)
    return 0


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from hybrid_hac.estimation.calibration import calibrate, load_log
    from hybrid_hac.robot import load_robot

    cal = calibrate(load_log(args.log), load_robot(args.robot), min_duration=args.min_duration)
    path = cal.save(args.out)  # only after a successful fit: a bad log writes nothing
    sys.stdout.write(
        f"{path}: {cal.duration:.1f} s of log; residual RMS per joint "
        f"{min(cal.residual_rms_before):.2f}-{max(cal.residual_rms_before):.2f} N m with the "
        f"URDF's joints, {min(cal.residual_rms_after):.2f}-{max(cal.residual_rms_after):.2f} "
        "N m calibrated\n"
    )
    p = cal.params
    if cal.trunk_residual_rms_before:
        sys.stdout.write(
            f"trunk: mass offset {p.trunk_mass_offset:+.3f} kg, centre of mass shift "
            f"({', '.join(f'{1000 * c:+.1f}' for c in p.trunk_com_offset)}) mm; IMU at "
            f"({', '.join(f'{1000 * c:+.1f}' for c in p.imu_position or ())}) mm; vertical "
            f"residual RMS {cal.trunk_residual_rms_before[2]:.2f} -> "
            f"{cal.trunk_residual_rms_after[2]:.2f} N\n"
        )
    if cal.force_wobble_p95 is not None:
        sys.stdout.write(
            f"observer: {', '.join(f'{k}={v!r}' for k, v in cal.observer.items())} (force "
            f"wobble on the log {cal.force_wobble_rms:.2f} N RMS, "
            f"{cal.force_wobble_p95:.2f} N at the 95th percentile)\n"
        )
    for line in cal.unidentified:
        sys.stdout.write(f"not identified: {line}\n")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from hybrid_hac.policy.checkpoint import load_low_level
    from hybrid_hac.policy.checkpoint import resolve_checkpoint as _resolve
    from hybrid_hac.policy.export import (
        ONNX_HINT,
        export_high_level,
        export_low_level,
        onnx_available,
    )
    from hybrid_hac.robot import load_robot

    low, deploy, _ = load_low_level(_resolve(args.low, what="low-level"))
    robot = load_robot(deploy.robot)
    paths = export_low_level(low, robot, args.out, action_scale=deploy.action_scale)
    if args.high is not None:
        from hybrid_hac.compliance.residual_policy import load_high_level_policy
        from hybrid_hac.policy.layouts import high_level_layout

        high, meta = load_high_level_policy(_resolve(args.high, what="high-level"))
        lay = high_level_layout(
            low.latent_size,
            bool(meta.get("impedance_conditioned", False)),
            force_input=meta["force_input"],
        )
        paths.update(
            {f"high_{k}": v for k, v in export_high_level(high, robot, lay, args.out).items()}
        )
    for k, v in paths.items():
        sys.stdout.write(f"{k}: {v}\n")
    if not onnx_available():
        sys.stdout.write(f"onnx: not written (the onnx package is not installed: {ONNX_HINT})\n")
    return 0


def _cmd_train_high(args: argparse.Namespace) -> int:
    from hybrid_hac.config import from_dict, replace
    from hybrid_hac.rl.high_level_train import HighLevelTrainConfig, train_high

    cfg = from_dict(HighLevelTrainConfig, _load_toml(args.config))
    law = _given(alpha=args.alpha, beta=args.beta, form=args.form)
    changes = _given(
        low_checkpoint=args.low,
        force_input=args.force_input,
        total_samples=args.samples,
        seed=args.seed,
        max_wall_time_s=args.max_wall_time,
    )
    if law:
        changes["law"] = cfg.law.replace(**law)
    if args.conditioned:
        changes["conditioned"] = True
    if args.law_prior:
        changes["law_prior"] = True
    if args.num_envs is not None:
        changes["env"] = replace(cfg.env, num_envs=args.num_envs)
    cfg = replace(cfg, **changes)
    sets = _assignments(args)
    path = train_high(
        cfg, args.out, resume=args.resume, progress=not args.no_progress, overrides=sets or None
    )
    _log_checkpoint(path)
    return 0


def _add_nproc_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--nproc",
        type=positive_int,
        default=1,
        help="data-parallel processes on this machine (torchrun --standalone; each steps "
        "--num-envs robots of its own; see hybrid_hac.rl.distributed)",
    )


def _launch_ranks(nproc: int, argv: list[str]) -> int:
    """Run this command line again as ``nproc`` ranks under torchrun; its exit status."""
    import subprocess

    rest, skip = [], False
    for a in argv:  # the same arguments without --nproc
        if skip or a.startswith("--nproc="):
            skip = False
            continue
        if a == "--nproc":
            skip = True
            continue
        rest.append(a)
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        f"--nproc-per-node={nproc}",
        "-m",
        "hybrid_hac.cli",
        *rest,
    ]
    log.info("launching %d ranks: %s", nproc, " ".join(cmd))
    return subprocess.call(cmd)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every working subcommand (imports nothing heavy: the
    subcommands import what they need when they run)."""
    parser = argparse.ArgumentParser(
        prog="hybrid-hac",
        description="Hierarchical active-compliance control for quadruped robots.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("robot", help="print a robot model summary (masses, joints, limits)")
    p.add_argument("--name", default="go1", help="robot model (go1, a1)")
    p.set_defaults(func=_cmd_robot)

    train = sub.add_parser("train", help="train a policy stage")
    tsub = train.add_subparsers(dest="stage", required=True)
    p = tsub.add_parser("low", help="stage one: the low-level locomotion policy (PPO + L_sup)")
    p.add_argument(
        "--config",
        help="TOML file of LowLevelConfig fields (unknown keys are errors) or a shipped "
        "preset's name (go1_low_v2)",
    )
    p.add_argument("--samples", type=positive_int, help="total robot-steps (default: the config's)")
    p.add_argument("--num-envs", type=positive_int, help="robots in parallel")
    p.add_argument("--ablation", choices=["full", "no-vel", "no-force", "no-both"])
    p.add_argument("--seed", type=int)
    p.add_argument("--backend", choices=["mujoco", "warp"], help="physics engine")
    p.add_argument("--warp-device", choices=["cuda", "cpu"], help="device of the warp backend")
    p.add_argument("--max-wall-time", type=float, help="stop after this many seconds")
    p.add_argument("--epochs", type=positive_int, help="PPO learning epochs (also on --resume)")
    p.add_argument(
        "--estimator-lr",
        type=float,
        help="fixed estimator learning rate (also on --resume); the default shares the "
        "policy's KL-adapted rate, and a separate one can stall the policy's",
    )
    _add_set_option(p, "env.disturbances.promote_tracking=0.5")
    p.add_argument("--resume", help="checkpoint to continue from")
    p.add_argument(
        "--init-from",
        help="another run's training state to begin from (weights, learning rate, curricula; "
        "the critic's new inputs start at zero weight)",
    )
    p.add_argument("--out", default="runs/low", help="output folder (checkpoint.pt, tb/)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_nproc_option(p)
    p.set_defaults(func=_cmd_train_low)

    p = tsub.add_parser(
        "paloco", help="the PA-LOCO-style baseline, one stage: teacher, student or residual"
    )
    p.add_argument("--config", help="TOML file of PaLocoTrainConfig fields")
    p.add_argument(
        "--stage",
        dest="paloco_stage",
        choices=["teacher", "student", "residual"],
        help="the stage to train (default: the config's, teacher)",
    )
    p.add_argument("--budget", type=positive_int, help="samples of all three stages (default 60 M)")
    p.add_argument("--num-envs", type=positive_int, help="robots in parallel")
    p.add_argument("--seed", type=int)
    p.add_argument("--max-wall-time", type=float, help="stop after this many seconds")
    _add_set_option(p, "distill_lr=5e-5")
    p.add_argument("--resume", help="this stage's checkpoint to continue from")
    p.add_argument("--init-from", help="the previous stage's checkpoint (student, residual)")
    p.add_argument("--out", default="runs/paloco", help="output folder (checkpoint.pt, tb/)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train_paloco)

    p = tsub.add_parser("high", help="stage two: the residual-command compliance policy")
    p.add_argument("--config", help="TOML file of HighLevelTrainConfig fields")
    p.add_argument("--low", help="frozen low-level checkpoint (path or shipped name)")
    p.add_argument("--alpha", type=float, help="force threshold [N]")
    p.add_argument("--beta", type=float, help="virtual impedance [N s/m]")
    p.add_argument("--form", choices=["paper", "continuous"], help="admittance-law form")
    p.add_argument(
        "--force-input",
        choices=["latent", "observer"],
        help="latent: the paper's o'_t; observer: also the model-based observer's force",
    )
    p.add_argument("--conditioned", action="store_true", help="(alpha, beta) in the observation")
    p.add_argument(
        "--law-prior",
        action="store_true",
        help="mean = admittance law on the observer's force + learned residual "
        "(needs --force-input observer)",
    )
    p.add_argument("--samples", type=positive_int, help="total robot-steps")
    p.add_argument("--num-envs", type=positive_int, help="robots in parallel")
    p.add_argument("--seed", type=int)
    p.add_argument("--max-wall-time", type=float)
    _add_set_option(p, "max_residual=3.0")
    p.add_argument("--resume", help="checkpoint to continue from")
    p.add_argument("--out", default="runs/high", help="output folder")
    p.add_argument("--no-progress", action="store_true")
    _add_nproc_option(p)
    p.set_defaults(func=_cmd_train_high)

    p = sub.add_parser(
        "calibrate",
        help="identify joint damping, friction and armature from a sample log (.npz)",
    )
    p.add_argument("log", help="sample log (MujocoDriver.save_log, calibration.save_log)")
    p.add_argument("-o", "--out", required=True, help="calibration JSON to write")
    p.add_argument("--robot", default="go1", help="robot model (go1, a1)")
    p.add_argument("--min-duration", type=float, default=10.0, help="shortest log [s]")
    p.set_defaults(func=_cmd_calibrate)

    p = sub.add_parser("export", help="export policies to ONNX and TorchScript (+ JSON layout)")
    p.add_argument("--low", default="go1_low", help="low-level checkpoint (path or shipped name)")
    p.add_argument("--high", help="high-level checkpoint (path or shipped name)")
    p.add_argument("--out", default="exported", help="output folder")
    p.set_defaults(func=_cmd_export)

    for register in _EXTRA_COMMANDS:
        register(sub)
    return parser


def _register_eval(subparsers) -> None:
    from hybrid_hac.eval.cli import register

    register(subparsers)


# Subcommand registrars added by other modules (eval, demo).
_EXTRA_COMMANDS: list = [_register_eval]


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``hybrid-hac`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    from hybrid_hac.errors import HybridHacError

    if getattr(args, "nproc", 1) > 1 and "WORLD_SIZE" not in os.environ:
        return _launch_ranks(args.nproc, list(sys.argv[1:] if argv is None else argv))
    try:
        return int(args.func(args) or 0)
    except HybridHacError as exc:
        log.error("%s", exc)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
