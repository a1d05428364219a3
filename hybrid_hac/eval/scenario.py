"""Evaluation scenarios: typed, validated descriptions of the paper's experiments.

A scenario is a TOML file (read with :mod:`tomllib`) whose keys are the fields of
:class:`Scenario`; :func:`load_scenario` takes a shipped name (``table2-instant``,
``compliance``, ...; see :func:`available_scenarios`) or a path. Unknown keys, wrong
types and inconsistent times are :class:`~hybrid_hac.errors.ConfigError` naming the
key (``disturbances.segments[1].end``).

Example::

    name = "push"
    episode_length = 6.0
    num_envs = 4
    controllers = ["hac-low", "hac-analytic"]

    [[commands]]
    start = 0.0
    command = [1.0, 0.0, 0.0]

    [[disturbances.segments]]
    start = 2.0
    end = 4.0
    force = [0.0, 30.0, 0.0]
    frame = "world"

Times are episode times [s]; every robot's episode starts at t = 0 (the runner
tracks only the first episode of each robot).
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from hybrid_hac.compliance.admittance import AdmittanceLaw
from hybrid_hac.config import from_dict
from hybrid_hac.errors import ConfigError
from hybrid_hac.eval.names import CONTROLLER_NAMES, available_scenarios, shipped_scenarios_dir
from hybrid_hac.sim.config import (
    TERRAIN_TYPES,
    CommandConfig,
    DisturbanceConfig,
    DomainRandConfig,
    EnvConfig,
    NoiseConfig,
    TerrainConfig,
)
from hybrid_hac.sim.disturbances import Leash

__all__ = [
    "CONTROLLER_NAMES",
    "CommandPhase",
    "ControllerVariant",
    "DisturbanceSpec",
    "ForceSegmentSpec",
    "HighLevelSpec",
    "ImpulseSpec",
    "RandomCommandSpec",
    "RandomProtocol",
    "Scenario",
    "TerrainSpec",
    "available_scenarios",
    "load_scenario",
    "scenario_env_config",
    "scenario_from_dict",
]

log = logging.getLogger(__name__)


Frame = Literal["world", "trunk"]


@dataclass(frozen=True)
class CommandPhase:
    """One piece of the piecewise-constant velocity command.

    Attributes:
        start: episode time the command starts [s]; it holds until the next phase.
        command: ``[vx, vy, wz]`` in the trunk frame [m/s, m/s, rad/s].
    """

    start: float = 0.0
    command: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class RandomCommandSpec:
    """Per-robot random commands (the training sampler, uniform, no curriculum).

    Attributes:
        vx_range: [m/s].
        vy_range: [m/s].
        wz_range: [rad/s].
        resample_time: a new command is drawn this often [s].
        zero_command_prob: share of standing (zero) commands.
    """

    vx_range: tuple[float, float] = (-1.0, 1.0)
    vy_range: tuple[float, float] = (-0.5, 0.5)
    wz_range: tuple[float, float] = (-1.0, 1.0)
    resample_time: float = 10.0
    zero_command_prob: float = 0.1


@dataclass(frozen=True)
class ForceSegmentSpec:
    """A constant force on the trunk centre of mass.

    Attributes:
        start: [s].
        end: [s], after ``start``; ``inf`` (the default) lasts to the end.
        force: ``(3,)`` [N].
        frame: ``"world"`` or ``"trunk"``.
    """

    start: float = 0.0
    end: float = math.inf
    force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frame: Frame = "world"


@dataclass(frozen=True)
class ImpulseSpec:
    """An instantaneous change of the trunk velocity.

    Attributes:
        time: [s].
        lin_vel: ``(3,)`` velocity change [m/s].
        ang_vel: ``(3,)`` angular-velocity change [rad/s].
        frame: ``"world"`` or ``"trunk"``.
    """

    time: float = 0.0
    lin_vel: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ang_vel: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frame: Frame = "world"


@dataclass(frozen=True)
class RandomProtocol:
    """Per-robot random disturbances at a fixed period (the paper's Table II protocols).

    Events come at ``start, start + period, ...``. ``kind = "impulse"``: each event is a
    velocity impulse of uniform magnitude in [0, ``impulse_lin_max``] (direction with a
    vertical part up to 0.3 of it) and an angular one in [0, ``impulse_ang_max``]
    (uniform direction), world frame, as in training. ``kind = "force"``: each event
    re-draws a sustained world-frame force of uniform magnitude in [0, ``force_max``]
    (vertical part up to ``force_vertical_ratio``), held until the next event. Draws
    are per robot, from the scenario seed, and identical for every controller.

    Attributes:
        kind: ``"impulse"`` or ``"force"``.
        period: time between events [s] (paper: 3).
        start: time of the first event [s].
        force_max: [N] (training: 50).
        force_vertical_ratio: bound of the vertical share of the force direction.
        impulse_lin_max: [m/s] (training: 1.5).
        impulse_ang_max: [rad/s] (training: 1.5).
    """

    kind: Literal["impulse", "force"] = "impulse"
    period: float = 3.0
    start: float = 3.0
    force_max: float = 50.0
    force_vertical_ratio: float = 0.3
    impulse_lin_max: float = 1.5
    impulse_ang_max: float = 1.5


@dataclass(frozen=True)
class DisturbanceSpec:
    """Scripted disturbances (same for every robot) and an optional random protocol.

    Attributes:
        segments: sustained forces; overlapping segments add up.
        impulses: velocity impulses.
        random: a per-robot random protocol added to the scripted part, or ``None``.
        leash: a guiding leash (:class:`~hybrid_hac.sim.disturbances.Leash`: an anchor
            moving along a path pulls the trunk through a spring-damper), or ``None``.
    """

    segments: tuple[ForceSegmentSpec, ...] = ()
    impulses: tuple[ImpulseSpec, ...] = ()
    random: RandomProtocol | None = None
    leash: Leash | None = None

    @property
    def empty(self) -> bool:
        """No disturbance at all."""
        return (
            not self.segments and not self.impulses and self.random is None and self.leash is None
        )


@dataclass(frozen=True)
class TerrainSpec:
    """The ground (see :class:`~hybrid_hac.sim.config.TerrainConfig`).

    Attributes:
        types: terrain types, shared equally among the robots; ``["flat"]`` is a plane
            (no tile border).
        level: difficulty level of every tile, or ``None`` to draw one per robot in
            ``[0, max_level]``.
        max_level: see ``level``.
        num_levels: levels of the type's difficulty scale.
        size: tile side [m]; a robot that walks past its tile's border (0.3 m inside)
            times out (counted as survived, its episode ends there).
        slope_max: slope of the hardest slope [rise/run] (0 makes ``rough_slope`` a
            rough flat ground).
        rough_noise: (easiest, hardest) amplitude of the roughness [m].
        variants: random tiles per (type, level).
    """

    types: tuple[str, ...] = ("flat",)
    level: int | None = 0
    max_level: int = 4
    num_levels: int = 10
    size: float = 8.0
    slope_max: float = 0.4
    rough_noise: tuple[float, float] = (0.02, 0.08)
    variants: int = 2


def _evaluation_law() -> AdmittanceLaw:
    """The evaluations' default law: the paper's (10, 10), bounded at 1.5 m/s."""
    return AdmittanceLaw(max_correction=1.5)


@dataclass(frozen=True)
class HighLevelSpec:
    """The compliance layer's settings (``hac-analytic``, ``hac``, ``hac-hybrid``).

    ``hac-analytic`` runs this law. ``hac`` and ``hac-hybrid`` with an
    impedance-conditioned policy feed it ``(alpha, beta)``; with a dedicated policy
    the trained impedance holds, and ``hac-hybrid``'s analytic fallback is the law the
    policy was trained against (form and threshold too, for every policy:
    :func:`~hybrid_hac.compliance.controller.align_with_high_level`).

    TOML: ``[high_level]`` with ``feed_back``, and ``[high_level.law]`` with the law's
    settings (``alpha``, ``beta``, ``form``, ``threshold_on``, ``max_correction``,
    ``heading_gain``, ``max_heading_rate``).

    Attributes:
        law: the admittance law
            (:class:`~hybrid_hac.compliance.admittance.AdmittanceLaw`; default the
            paper's alpha = beta = 10 and form, bounded at 1.5 m/s). Its heading
            option (``heading_gain`` > 0: turn toward the force) is ``hac-analytic``'s.
        feed_back: write the correction into the command the low level sees; False
            only records it (the paper's compliance-characteristic experiment).
    """

    law: AdmittanceLaw = field(default_factory=_evaluation_law)
    feed_back: bool = True


@dataclass(frozen=True)
class ControllerVariant:
    """A registered controller run under its own label with its own high level or law.

    TOML: ``[[variants]]`` tables, run after ``controllers``, e.g.
    ``label = "hac-b30"``, ``controller = "hac"``, ``high_checkpoint = "go1_high_b30"``;
    or the impedance-conditioned policy at another impedance:
    ``controller = "hac"``, ``high_checkpoint = "go1_high_conditioned"``, ``beta = 30.0``;
    or another low level: ``label = "hac-low-b60"``, ``controller = "hac-low"``,
    ``low_checkpoint = "runs/baselines/hac_low_scratch/checkpoint.pt"``.

    Attributes:
        label: its column in the report and its key in ``metrics.json``; unique, not a
            registered name.
        controller: one of :data:`CONTROLLER_NAMES`.
        high_checkpoint: replaces the scenario's high-level checkpoint (path or shipped
            name), or ``None``.
        low_checkpoint: replaces the scenario's (and the command line's) low-level
            checkpoint, or ``None``.
        alpha, beta: replace ``high_level.law.alpha`` / ``beta`` [N], [N s/m] (the law
            of ``hac-analytic``, the inputs of a conditioned policy), or ``None``.
        heading_gain: replaces ``high_level.law.heading_gain`` (``hac-analytic``), or
            ``None``.
    """

    label: str
    controller: str
    high_checkpoint: str | None = None
    low_checkpoint: str | None = None
    alpha: float | None = None
    beta: float | None = None
    heading_gain: float | None = None

    def scenario_for(self, s: Scenario) -> Scenario:
        """``s`` with this variant's high level and law settings (the law validated:
        :class:`ConfigError` naming the setting)."""
        changes = {
            k: v
            for k, v in (
                ("alpha", self.alpha),
                ("beta", self.beta),
                ("heading_gain", self.heading_gain),
            )
            if v is not None
        }
        h = s.high_level
        h = dataclasses.replace(h, law=h.law.replace(**changes))
        return dataclasses.replace(
            s,
            high_level=h,
            high_checkpoint=self.high_checkpoint or s.high_checkpoint,
            low_checkpoint=self.low_checkpoint or s.low_checkpoint,
        )


@dataclass(frozen=True)
class Scenario:
    """One evaluation experiment.

    Attributes:
        name: short identifier (file stem for shipped scenarios).
        description: what it reproduces.
        num_envs: robots in parallel (the CLI's ``--num-envs`` overrides it).
        episode_length: [s]; every robot runs one episode of this length.
        seed: seed of the environment and of the random disturbance draws.
        terrain: the ground.
        commands: piecewise-constant command, phases by increasing ``start``, the
            first at 0.
        random_commands: per-robot random commands instead of ``commands``.
        disturbances: forces and impulses on the trunk.
        noise: sensor noise on the policy observation (training's levels).
        randomization: domain randomization (training's ranges).
        friction: ground friction range ``[low, high]`` drawn uniformly per robot in
            place of the training's range (with ``randomization``; e.g. an icy-ground
            study); ``None`` keeps the training's range and skew.
        friction_cone: MuJoCo friction cone of the contacts, ``"elliptic"`` (Coulomb's)
            or ``"pyramidal"`` (the figures before 2026-12-18), see
            :class:`hybrid_hac.sim.config.EnvConfig`.
        controllers: names from :data:`CONTROLLER_NAMES`, run one after the other on
            the same seeds.
        variants: labelled controllers with their own high level or law
            (:class:`ControllerVariant`), run after ``controllers``.
        high_level: compliance-layer settings.
        low_checkpoint: low-level policy checkpoint (path or shipped name);
            ``None`` = the shipped ``go1_low``.
        high_checkpoint: high-level checkpoint (path or shipped name) for ``hac`` /
            ``hac-hybrid``; ``None`` = the shipped ``go1_high_b10``.
        num_threads: threads stepping MuJoCo (0 = all cores).
        initial_yaw: every robot's heading at the start [rad], so that world-frame
            forces have a fixed direction relative to it (0: a world +x force pushes
            the robot forward); ``None`` draws the heading at random.
    """

    name: str = ""
    description: str = ""
    num_envs: int = 16
    episode_length: float = 20.0
    seed: int = 0
    terrain: TerrainSpec = field(default_factory=TerrainSpec)
    commands: tuple[CommandPhase, ...] = (CommandPhase(),)
    random_commands: RandomCommandSpec | None = None
    disturbances: DisturbanceSpec = field(default_factory=DisturbanceSpec)
    noise: bool = True
    randomization: bool = True
    friction: tuple[float, float] | None = None
    friction_cone: Literal["elliptic", "pyramidal"] = "elliptic"
    controllers: tuple[str, ...] = ("hac-low",)
    variants: tuple[ControllerVariant, ...] = ()
    high_level: HighLevelSpec = field(default_factory=HighLevelSpec)
    low_checkpoint: str | None = None
    high_checkpoint: str | None = None
    num_threads: int = 0
    initial_yaw: float | None = 0.0

    def __post_init__(self) -> None:
        _validate(self)

    @property
    def controller_labels(self) -> tuple[str, ...]:
        """Every controller the scenario runs: ``controllers`` then the variants' labels."""
        return tuple(self.controllers) + tuple(v.label for v in self.variants)

    def command_at(self, t: float) -> tuple[float, float, float]:
        """The scheduled command at episode time ``t`` [s]."""
        cmd = self.commands[0].command
        for ph in self.commands:
            if t + 1e-9 >= ph.start:
                cmd = ph.command
        return cmd

    def phase_bounds(self) -> list[tuple[float, float]]:
        """Phases for per-phase metrics: ``[(start, end), ...]`` [s] split at every
        command change and every scripted disturbance start, end and impulse."""
        cuts = {0.0, self.episode_length}
        if self.random_commands is None:
            cuts.update(ph.start for ph in self.commands)
        for s in self.disturbances.segments:
            cuts.update((s.start, s.end))
        cuts.update(i.time for i in self.disturbances.impulses)
        pts = sorted(c for c in cuts if 0.0 <= c <= self.episode_length)
        return [(a, b) for a, b in itertools.pairwise(pts) if b - a > 1e-9]


def _err(key: str, msg: str) -> ConfigError:
    return ConfigError(f"{key}: {msg}")


_MAY_BE_INFINITE = re.compile(r"disturbances\.segments\[\d+\]\.end")
"""Keys whose value may be ``inf`` (a segment that lasts to the end)."""


def _non_finite(value, key: str):
    """The first key under ``value`` (a dataclass, tuple or number) whose number is
    NaN or infinite (``inf`` allowed where :data:`_MAY_BE_INFINITE` says), or None."""
    if dataclasses.is_dataclass(value):
        for f in dataclasses.fields(value):
            bad = _non_finite(getattr(value, f.name), f"{key}.{f.name}" if key else f.name)
            if bad is not None:
                return bad
    elif isinstance(value, tuple | list):
        for i, v in enumerate(value):
            bad = _non_finite(v, f"{key}[{i}]")
            if bad is not None:
                return bad
    elif isinstance(value, float) and not math.isfinite(value):
        if not (value == math.inf and _MAY_BE_INFINITE.fullmatch(key)):
            return key, value
    return None


def _validate(s: Scenario) -> None:
    bad = _non_finite(s, "")
    if bad is not None:
        raise _err(bad[0], f"expected a finite number, got {bad[1]}")
    if not s.name:
        raise _err("name", "expected a non-empty string")
    if s.num_envs < 1:
        raise _err("num_envs", f"expected >= 1, got {s.num_envs}")
    if not s.episode_length > 0:
        raise _err("episode_length", f"expected > 0 [s], got {s.episode_length}")
    if s.num_threads < 0:
        raise _err("num_threads", f"expected >= 0, got {s.num_threads}")
    if not s.commands:
        raise _err("commands", "expected at least one phase")
    if s.commands[0].start != 0.0:
        raise _err(
            "commands[0].start", f"the first phase must start at 0, got {s.commands[0].start}"
        )
    for i in range(1, len(s.commands)):
        a, b = s.commands[i - 1].start, s.commands[i].start
        if not b > a:
            raise _err(f"commands[{i}].start", f"expected after the previous phase's {a}, got {b}")
    end = s.episode_length

    def _in_episode(key: str, t: float) -> None:
        # Not an error: a scenario cut short for a quick run keeps its later events.
        if not t < end:
            log.warning(
                "scenario %r: %s = %g s is not before the episode's end (%g s): it never happens",
                s.name,
                key,
                t,
                end,
            )

    for i, c in enumerate(s.commands):
        _in_episode(f"commands[{i}].start", c.start)
    if s.random_commands is not None:
        rc = s.random_commands
        for k in ("vx_range", "vy_range", "wz_range"):
            lo, hi = getattr(rc, k)
            if lo > hi:
                raise _err(f"random_commands.{k}", f"expected [low, high], got [{lo}, {hi}]")
        if not rc.resample_time > 0:
            raise _err("random_commands.resample_time", f"expected > 0 [s], got {rc.resample_time}")
        if not 0.0 <= rc.zero_command_prob <= 1.0:
            raise _err("random_commands.zero_command_prob", "expected in [0, 1]")
    d = s.disturbances
    for i, seg in enumerate(d.segments):
        if seg.start < 0:
            raise _err(f"disturbances.segments[{i}].start", f"expected >= 0 [s], got {seg.start}")
        if not seg.end > seg.start:
            raise _err(
                f"disturbances.segments[{i}].end",
                f"must be after start ({seg.start} s), got {seg.end} s",
            )
        _in_episode(f"disturbances.segments[{i}].start", seg.start)
    for i, imp in enumerate(d.impulses):
        if imp.time < 0:
            raise _err(f"disturbances.impulses[{i}].time", f"expected >= 0 [s], got {imp.time}")
        _in_episode(f"disturbances.impulses[{i}].time", imp.time)
    if d.random is not None:
        r = d.random
        if not r.period > 0:
            raise _err("disturbances.random.period", f"expected > 0 [s], got {r.period}")
        if r.start < 0:
            raise _err("disturbances.random.start", f"expected >= 0 [s], got {r.start}")
        _in_episode("disturbances.random.start", r.start)
        for k in ("force_max", "impulse_lin_max", "impulse_ang_max"):
            if getattr(r, k) < 0:
                raise _err(f"disturbances.random.{k}", f"expected >= 0, got {getattr(r, k)}")
        if not 0.0 <= r.force_vertical_ratio <= 1.0:
            raise _err("disturbances.random.force_vertical_ratio", "expected in [0, 1]")
    if s.friction is not None:
        lo, hi = s.friction
        if not 0.0 < lo <= hi:
            raise _err("friction", f"expected [low, high] with 0 < low <= high, got [{lo}, {hi}]")
        if not s.randomization:
            raise _err("friction", "needs randomization = true (it replaces the training's range)")
    t = s.terrain
    unknown = [x for x in t.types if x not in TERRAIN_TYPES]
    if unknown or not t.types:
        raise _err("terrain.types", f"unknown {unknown}; expected some of {list(TERRAIN_TYPES)}")
    if t.num_levels < 1:
        raise _err("terrain.num_levels", f"expected >= 1, got {t.num_levels}")
    if t.level is not None and not 0 <= t.level < t.num_levels:
        raise _err("terrain.level", f"expected 0..{t.num_levels - 1} or absent, got {t.level}")
    if not 0 <= t.max_level < t.num_levels:
        raise _err("terrain.max_level", f"expected 0..{t.num_levels - 1}, got {t.max_level}")
    if not t.size > 1.0:
        raise _err("terrain.size", f"expected > 1 [m], got {t.size}")
    if t.variants < 1:
        raise _err("terrain.variants", f"expected >= 1, got {t.variants}")
    if not s.controllers:
        raise _err("controllers", f"expected at least one of {list(CONTROLLER_NAMES)}")
    for i, c in enumerate(s.controllers):
        if c not in CONTROLLER_NAMES:
            raise _err(
                f"controllers[{i}]", f"unknown {c!r}; expected one of {list(CONTROLLER_NAMES)}"
            )
    seen = set(s.controllers)
    for i, v in enumerate(s.variants):
        key = f"variants[{i}]"
        if not v.label or v.label in CONTROLLER_NAMES or v.label in seen:
            raise _err(
                f"{key}.label",
                f"expected a new name (not a registered controller or another label), "
                f"got {v.label!r}",
            )
        seen.add(v.label)
        if v.controller not in CONTROLLER_NAMES:
            raise _err(
                f"{key}.controller",
                f"unknown {v.controller!r}; expected one of {list(CONTROLLER_NAMES)}",
            )
        if v.alpha is not None and v.alpha < 0:
            raise _err(f"{key}.alpha", f"expected >= 0 [N], got {v.alpha}")
        if v.beta is not None and not v.beta > 0:
            raise _err(f"{key}.beta", f"expected > 0 [N s/m], got {v.beta}")
        if v.heading_gain is not None and v.heading_gain < 0:
            raise _err(f"{key}.heading_gain", f"expected >= 0, got {v.heading_gain}")
    if d.leash is not None:
        _in_episode("disturbances.leash.start", d.leash.start)
    # The law checks its own settings when it is built (high_level.law.*).


def scenario_from_dict(data: dict, default_name: str = "") -> Scenario:
    """A :class:`Scenario` from a mapping (a parsed TOML file).

    Raises:
        ConfigError: unknown key, wrong type or inconsistent value; the message names
            the key.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"scenario: expected a table, got {data!r}")
    if "name" not in data and default_name:
        data = {**data, "name": default_name}
    try:
        return from_dict(Scenario, data)
    except TypeError as exc:  # a dataclass refused its arguments
        raise ConfigError(f"scenario: {exc}") from exc


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a shipped scenario by name, or a TOML file by path.

    Raises:
        ConfigError: unknown name (the message lists the shipped ones), a file that is
            not valid TOML, or an invalid scenario.
    """
    p = Path(name_or_path)
    if p.is_file():
        text = p.read_bytes()
        stem, where = p.stem, str(p)
    else:
        f = shipped_scenarios_dir() / f"{name_or_path}.toml"
        if not f.is_file():
            raise ConfigError(
                f"scenario {str(name_or_path)!r}: not a file and not a shipped scenario "
                f"(shipped: {', '.join(available_scenarios())})"
            )
        text = f.read_bytes()
        stem, where = str(name_or_path), f"shipped scenario {name_or_path}"
    try:
        data = tomllib.loads(text.decode())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{where}: not valid TOML: {exc}") from exc
    try:
        return scenario_from_dict(data, default_name=stem)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def scenario_env_config(s: Scenario, num_envs: int | None = None) -> EnvConfig:
    """The :class:`~hybrid_hac.sim.config.EnvConfig` of a scenario.

    Commands come from the schedule (the runner writes them every step; the sampler is
    fixed to the first phase) or from the uniform sampler of ``random_commands``;
    terrain curriculum off; disturbance mode ``"scripted"`` (the runner installs the
    script) or ``"none"``.
    """
    t = s.terrain
    n_types = len(t.types)
    terrain = TerrainConfig(
        types=tuple(t.types),
        proportions=tuple([1.0 / n_types] * n_types),
        num_levels=t.num_levels,
        size=t.size,
        variants=t.variants,
        curriculum=False,
        initial_max_level=t.max_level,
        level=t.level,
        slope_max=t.slope_max,
        rough_noise=tuple(t.rough_noise),
    )
    if s.random_commands is None:
        commands = CommandConfig(
            curriculum=False,
            fixed=tuple(s.commands[0].command),
            resample_time=s.episode_length + 1.0,
            zero_command_prob=0.0,
        )
    else:
        rc = s.random_commands
        commands = CommandConfig(
            vx_range=tuple(rc.vx_range),
            vy_range=tuple(rc.vy_range),
            wz_range=tuple(rc.wz_range),
            curriculum=False,
            resample_time=rc.resample_time,
            zero_command_prob=rc.zero_command_prob,
        )
    return EnvConfig(
        num_envs=s.num_envs if num_envs is None else num_envs,
        episode_length=s.episode_length,
        num_threads=s.num_threads,
        terrain=terrain,
        commands=commands,
        domain_rand=(
            DomainRandConfig(enabled=s.randomization)
            if s.friction is None
            else DomainRandConfig(enabled=s.randomization, friction=tuple(s.friction))
        ),
        noise=NoiseConfig(enabled=s.noise),
        disturbances=DisturbanceConfig(
            mode="none" if s.disturbances.empty else "scripted", curriculum=False
        ),
        initial_yaw=s.initial_yaw,
        friction_cone=s.friction_cone,
    )
