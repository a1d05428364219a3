"""The analytic admittance law and the resistance-compliance reward built on it.

The law maps the external force on the trunk to a residual velocity command
``a' = [dvx, dvy, dwz]`` (HAC-LOCO, Sec. III-B): no correction while the force stays
under the threshold ``alpha`` [N] (the robot resists), and above it a horizontal
velocity correction along the force whose size grows with slope ``1/beta``
[(m/s)/N] (the robot complies). The yaw-rate residual ``dwz`` is zero by default: the
heading is held (the paper's reward penalises ``a'_z``). The paper's heading option
("extended to align a robot's heading with the direction of an external force") is
``heading_gain`` > 0: above the threshold ``dwz = clip(heading_gain * bearing,
+-max_heading_rate)``, ``bearing = atan2(f_y, f_x)`` the force's direction in the
command's (trunk) frame, so the robot turns toward a pull (:func:`heading_rate`).

Two forms are offered (``form``):

* ``"paper"``: ``f_xy / beta * (1 + alpha / |f_xy|)``, i.e. magnitude
  ``(|f_xy| + alpha) / beta``. This is the paper's target verbatim. It JUMPS from 0
  to ``2 * alpha / beta`` when the force crosses the threshold (1 m/s for the
  paper's ``alpha = beta = 10``). It is kept so that checkpoints trained against the
  paper's reward can be reproduced.
* ``"continuous"``: magnitude ``(|f_xy| - alpha) / beta``, a dead zone followed by
  a ramp that starts at zero at the threshold. Same slope, no jump; preferred for
  deployment as a fallback law, where a 1 m/s step in the command is a kick.

Threshold choice (``threshold_on``): the paper switches its reward on the full 3D
norm ``||f||`` but builds the target from ``f_xy``. We default to ``"xy"``: the
threshold is on ``|f_xy|``, the plane the law acts in, so a load along the trunk's
z axis (a payload, a hand pressing down on a level trunk) never produces a
horizontal correction. (On a tilted trunk a world-vertical load has a trunk-frame
horizontal part, ``|f| sin(pitch)``: 40 N at 20 deg is 13.7 N along x, above
``alpha = 10``. The law acts on what it is given; the controller gives it the
trunk-frame force, the frame of the command.) ``"xyz"``
reproduces the paper's switch. Note what ``"xyz"`` does with the paper form: a
force with ``||f|| > alpha`` but a small ``|f_xy|`` gets a correction of at least
``alpha / beta`` along the (noise-dominated) direction of ``f_xy``; with the
continuous form the ramp ``max(|f_xy| - alpha, 0)`` makes ``"xyz"`` and ``"xy"``
identical. A force with ``f_xy = 0`` exactly gets no correction in every case.

Frames: the law is frame-agnostic in the horizontal plane; it returns the
correction in the frame the force is given in. The low-level policy's command is in
the trunk frame (its velocity is tracked in the trunk frame in training), so the
controller passes ``force_body``.

Every function here accepts NumPy arrays and torch tensors (any device, autograd
kept) through the same code: only operators, indexing, ``.sum`` and ``where`` are
used. The reward calls the very function the law uses, so the learned policy's
target and the analytic fallback cannot drift apart.

Example::

    >>> law = AdmittanceLaw(alpha=10.0, beta=10.0, form="continuous")
    >>> law.correction(np.array([30.0, 0.0, 0.0])).tolist()
    [2.0, 0.0, 0.0]
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from hybrid_hac.config import from_dict, replace
from hybrid_hac.errors import ConfigError, InputError

__all__ = [
    "limit_residual",
    "FORMS",
    "THRESHOLD_ON",
    "AdmittanceForm",
    "ThresholdOn",
    "AdmittanceLaw",
    "admittance_correction",
    "compliance_reward",
    "heading_rate",
    "law_correction_unchecked",
]

AdmittanceForm = Literal["paper", "continuous"]
ThresholdOn = Literal["xy", "xyz"]

FORMS: tuple[str, ...] = ("paper", "continuous")
"""The known forms of the law."""
THRESHOLD_ON: tuple[str, ...] = ("xy", "xyz")
"""Which force norm the threshold ``alpha`` is compared with."""


# --------------------------------------------------------------------------- helpers


def _is_torch(x: Any) -> bool:
    return type(x).__module__.split(".")[0] == "torch"


def _where(cond: Any, a: Any, b: Any) -> Any:
    if type(cond) in (bool, np.bool_):  # one force (the controller's): no array round trip
        return a if cond else b
    if _is_torch(cond):
        import torch

        return torch.where(cond, a, b)
    return np.where(cond, a, b)


def _all(cond: Any) -> bool:
    if _is_torch(cond):
        return bool(cond.all())
    return bool(np.all(cond))


def _as_float(x: Any, name: str) -> Any:
    """A floating NumPy array or torch tensor from ``x`` (lists become NumPy)."""
    if type(x) is np.ndarray and x.dtype.kind == "f":
        return x
    if _is_torch(x):
        if not x.is_floating_point():
            import torch

            x = x.to(torch.get_default_dtype())
        return x
    try:
        arr = np.asarray(x)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected a numeric array, got {type(x).__name__}") from exc
    if arr.dtype.kind in "biu":
        arr = arr.astype(np.float64)
    elif arr.dtype.kind != "f":
        raise InputError(f"{name}: expected a numeric array, got dtype {arr.dtype}")
    return arr


def _like(x: Any, ref: Any) -> Any:
    """``x`` converted to the array kind (and, for torch, dtype/device) of ``ref``."""
    if _is_torch(ref) and not _is_torch(x):
        import torch

        return torch.as_tensor(np.asarray(x), dtype=ref.dtype, device=ref.device)
    if _is_torch(x) and not _is_torch(ref):
        return x.detach().cpu().numpy()
    if _is_torch(x):
        return x.to(dtype=ref.dtype, device=ref.device)
    return x


def _check_last_dim(x: Any, sizes: tuple[int, ...], name: str, unit: str) -> None:
    shape = tuple(x.shape)
    if len(shape) == 0 or shape[-1] not in sizes:
        want = " or ".join(f"(..., {s})" for s in sizes)
        raise InputError(f"{name}: expected shape {want} [{unit}], got {shape}")


OVERFLOW_FORCE = 1e6
"""[N] a force no sensor reports: a law must give it a finite correction."""


def _check_law_params(
    alpha: Any, beta: Any, form: str, threshold_on: str, max_correction: float | None
) -> None:
    """Raise :class:`ConfigError` naming the first bad parameter."""
    if form not in FORMS:
        raise ConfigError(f"form: expected one of {FORMS}, got {form!r}")
    if threshold_on not in THRESHOLD_ON:
        raise ConfigError(f"threshold_on: expected one of {THRESHOLD_ON}, got {threshold_on!r}")
    a = alpha if _is_torch(alpha) else np.asarray(alpha, dtype=float)
    b = beta if _is_torch(beta) else np.asarray(beta, dtype=float)
    if not _all((a >= 0) & (a < math.inf)):
        raise ConfigError(f"alpha: expected a finite force threshold >= 0 [N], got {alpha!r}")
    if not _all((b > 0) & (b < math.inf)):
        raise ConfigError(f"beta: expected a finite virtual impedance > 0 [N s/m], got {beta!r}")
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        top = (a + OVERFLOW_FORCE) / b  # the largest correction the law can be asked for
    finite = top.isfinite() if _is_torch(top) else np.isfinite(top)
    if not _all(finite):
        raise ConfigError(
            f"beta: {beta!r} N s/m makes the correction overflow (alpha + "
            f"{OVERFLOW_FORCE:g} N over beta is not a finite number); expected a virtual "
            "impedance of a physical size (the paper's: 10-30 N s/m)"
        )
    if max_correction is not None and not (0 < max_correction < math.inf):
        raise ConfigError(
            f"max_correction: expected None or a finite bound > 0 [m/s], got {max_correction!r}"
        )


# --------------------------------------------------------------------------- the law


def admittance_correction(
    force: Any,
    alpha: Any,
    beta: Any,
    form: AdmittanceForm = "paper",
    threshold_on: ThresholdOn = "xy",
    max_correction: float | None = None,
) -> Any:
    """The law's horizontal velocity correction for a horizontal (or 3D) force.

    This is the one implementation of the law; :class:`AdmittanceLaw` and
    :func:`compliance_reward` both call it.

    Args:
        force: (..., 2) ``[fx, fy]`` or (..., 3) ``[fx, fy, fz]`` external force on the
            trunk [N], in the horizontal frame the command is expressed in (the trunk
            frame for the low-level policy: pass ``force_body``). NumPy or torch.
            ``fz`` is only read when ``threshold_on="xyz"``.
        alpha: force threshold [N], >= 0; a float, or an array of the same kind as
            ``force`` broadcastable to its batch shape ``force.shape[:-1]``.
        beta: virtual impedance [N s/m] (= [N / (m/s)]), > 0; float or array as ``alpha``.
        form: ``"paper"`` (magnitude ``(|f_xy| + alpha) / beta``, jumps by
            ``2 alpha / beta`` at the threshold) or ``"continuous"`` (magnitude
            ``(|f_xy| - alpha) / beta``, zero at the threshold).
        threshold_on: ``"xy"`` compares ``|f_xy|`` with ``alpha`` (default), ``"xyz"``
            compares ``||f||`` (the paper's condition); needs (..., 3).
        max_correction: optional bound on the correction's magnitude [m/s]; a larger
            correction is scaled down to it, its direction kept.

    Returns:
        (..., 2) ``[dvx, dvy]`` [m/s], parallel to ``f_xy``, same kind (and, for
        torch, dtype and device) as ``force``. NaN in ``force`` propagates.
    """
    _check_law_params(alpha, beta, form, threshold_on, max_correction)
    return _correction_of_checked_law(
        _as_float(force, "force"), alpha, beta, form, threshold_on, max_correction
    )


def _correction_of_checked_law(
    f: Any, alpha: Any, beta: Any, form: str, threshold_on: str, max_correction: float | None
) -> Any:
    """:func:`admittance_correction` once the law's parameters are known to be valid:
    the force's shape is checked, then the law applied."""
    _check_last_dim(f, (2, 3), "force", "N")
    if threshold_on == "xyz" and f.shape[-1] != 3:
        raise InputError(
            "force: threshold_on='xyz' needs the vertical component: expected shape "
            f"(..., 3) [N], got {tuple(f.shape)}"
        )
    return law_correction_unchecked(f, alpha, beta, form, threshold_on, max_correction)


def law_correction_unchecked(
    f: Any,
    alpha: Any,
    beta: Any,
    form: AdmittanceForm = "paper",
    threshold_on: ThresholdOn = "xy",
    max_correction: float | None = None,
) -> Any:
    """:func:`admittance_correction`'s arithmetic without its checks.

    For graphs that are traced or exported (a network whose mean is the law plus a
    learned residual: :class:`hybrid_hac.compliance.residual_policy.LawPrior`), where a check on a
    tensor's values would be frozen into the graph. ``f`` must be a floating array or
    tensor of shape (..., 2) or (..., 3) (3 for ``threshold_on="xyz"``); the caller
    validates the parameters once (:func:`admittance_correction` does both).
    """
    fx, fy = f[..., 0], f[..., 1]
    sq_xy = fx * fx + fy * fy
    if threshold_on == "xyz":
        sq_threshold = sq_xy + f[..., 2] * f[..., 2]
    else:
        sq_threshold = sq_xy
    has_xy = sq_xy > 0
    one = sq_xy * 0 + 1
    # |f_xy|, with 1 where f_xy = 0 so that no branch (nor its gradient) divides by zero.
    norm_xy = _where(has_xy, sq_xy, one) ** 0.5
    # Compare squares: exact at the threshold, no sqrt rounding; alpha >= 0.
    above = (sq_threshold > alpha * alpha) & has_xy
    if form == "paper":
        magnitude = (norm_xy + alpha) / beta
    else:
        ramp = norm_xy - alpha
        magnitude = _where(ramp > 0, ramp, ramp * 0) / beta
    if max_correction is not None:
        magnitude = _where(magnitude > max_correction, magnitude * 0 + max_correction, magnitude)
    gain = _where(above, magnitude / norm_xy, one * 0)
    return f[..., :2] * gain[..., None]


def _check_heading(heading_gain: float, max_heading_rate: float) -> None:
    if not (heading_gain >= 0 and math.isfinite(heading_gain)):
        raise ConfigError(
            f"heading_gain: expected a finite gain >= 0 [(rad/s)/rad], got {heading_gain!r}"
        )
    if not (max_heading_rate > 0 and math.isfinite(max_heading_rate)):
        raise ConfigError(
            f"max_heading_rate: expected a finite bound > 0 [rad/s], got {max_heading_rate!r}"
        )


def heading_rate(
    force: Any,
    alpha: Any,
    heading_gain: float,
    max_heading_rate: float = 1.0,
    threshold_on: ThresholdOn = "xy",
) -> Any:
    """The heading option's yaw-rate residual: turn toward the force above the threshold.

    Args:
        force: (..., 2) or (..., 3) trunk-frame force [N] (NumPy or torch).
        alpha: force threshold [N] (the law's).
        heading_gain: [(rad/s)/rad], >= 0; 0 holds the heading.
        max_heading_rate: bound on ``|dwz|`` [rad/s], > 0.
        threshold_on: as in :func:`admittance_correction`.

    Returns:
        (...,) ``dwz = clip(heading_gain * atan2(f_y, f_x), +-max_heading_rate)``
        [rad/s] where the force is above the threshold, else 0; positive turns left.
    """
    _check_heading(heading_gain, max_heading_rate)
    f = _as_float(force, "force")
    _check_last_dim(f, (2, 3), "force", "N")
    fx, fy = f[..., 0], f[..., 1]
    sq_xy = fx * fx + fy * fy
    sq = sq_xy + f[..., 2] * f[..., 2] if threshold_on == "xyz" else sq_xy
    if _is_torch(f):
        import torch

        bearing = torch.atan2(fy, fx)
    else:
        bearing = np.arctan2(fy, fx)
    rate = heading_gain * bearing
    rate = _where(rate > max_heading_rate, rate * 0 + max_heading_rate, rate)
    rate = _where(rate < -max_heading_rate, rate * 0 - max_heading_rate, rate)
    above = (sq > alpha * alpha) & (sq_xy > 0)
    return _where(above, rate, rate * 0)


def compliance_reward(
    a_prime: Any,
    force: Any,
    alpha: Any,
    beta: Any,
    form: AdmittanceForm = "paper",
    threshold_on: ThresholdOn = "xy",
    max_correction: float | None = None,
    heading_gain: float = 0.0,
    max_heading_rate: float = 1.0,
) -> Any:
    """The resistance-compliance reward ``r_comp`` of HAC-LOCO (Sec. III-B).

    ``-||a'||^2`` below the threshold, ``-||a'_xy - target_xy||^2 - a'_wz^2`` above it,
    where ``target_xy`` is :func:`admittance_correction` (with the heading option the
    yaw term is ``-(a'_wz - heading_rate(f))^2``, :func:`heading_rate`). Since the law is zero below
    the threshold, both cases are ``-||a' - law(f)||^2`` with
    ``law(f) = [target_xy, 0]``: the reward is 0, its maximum, exactly at the law's
    output, and its gradient in ``a'`` there is zero. (The paper's ``a'_z`` is the
    third action entry, the yaw-rate residual ``dwz``.)

    Args:
        a_prime: (..., 3) residual command ``[dvx, dvy, dwz]`` [m/s, m/s, rad/s],
            NumPy or torch; the result has its kind, dtype and device.
        force: (..., 2) or (..., 3) external trunk force in the command's frame [N],
            same batch shape as ``a_prime``; converted to ``a_prime``'s kind.
        alpha, beta, form, threshold_on, max_correction: as in
            :func:`admittance_correction`. ``threshold_on="xyz"`` is the paper's
            ``||f|| > alpha`` condition.
        heading_gain, max_heading_rate: the heading option (:func:`heading_rate`);
            0 (default) holds the heading.

    Returns:
        (...,) reward [(m/s)^2 in mixed units], <= 0. NaN propagates.
    """
    a = _as_float(a_prime, "a_prime")
    _check_last_dim(a, (3,), "a_prime", "m/s, m/s, rad/s")
    f = _like(_as_float(force, "force"), a)
    _check_last_dim(f, (2, 3), "force", "N")
    if tuple(f.shape[:-1]) != tuple(a.shape[:-1]):
        raise InputError(
            f"force: expected batch shape {tuple(a.shape[:-1])} (that of a_prime), "
            f"got {tuple(f.shape[:-1])}"
        )
    target_xy = admittance_correction(f, alpha, beta, form, threshold_on, max_correction)
    dx = a[..., 0] - target_xy[..., 0]
    dy = a[..., 1] - target_xy[..., 1]
    dwz = a[..., 2]
    if heading_gain > 0:
        dwz = dwz - heading_rate(f, alpha, heading_gain, max_heading_rate, threshold_on)
    return -(dx * dx + dy * dy + dwz * dwz)


@dataclass(frozen=True)
class AdmittanceLaw:
    """The analytic compliance law, configured once, used as fallback and as reward target.

    Attributes:
        alpha: force threshold [N], >= 0: under it the robot resists (no correction).
        beta: virtual impedance [N s/m], > 0: smaller is more compliant; the
            correction grows with slope ``1 / beta`` [(m/s)/N] above the threshold.
        form: ``"paper"`` (the paper's target, jumps to ``2 alpha / beta`` at the
            threshold) or ``"continuous"`` (ramps from zero). Record it with every
            checkpoint trained against :meth:`reward`.
        threshold_on: ``"xy"`` (default: threshold on ``|f_xy|``, the plane the law
            acts in) or ``"xyz"`` (the paper's ``||f||``).
        max_correction: optional bound on the horizontal correction's magnitude
            [m/s]; ``None`` leaves it unbounded (the paper's reward).
        heading_gain: the heading option [(rad/s)/rad] (:func:`heading_rate`): above
            the threshold the robot turns toward the force; 0 (default, the paper's
            experiments) holds the heading.
        max_heading_rate: bound on the heading option's ``|dwz|`` [rad/s].
    """

    alpha: float = 10.0
    beta: float = 10.0
    form: AdmittanceForm = "paper"
    threshold_on: ThresholdOn = "xy"
    max_correction: float | None = None
    heading_gain: float = 0.0
    max_heading_rate: float = 1.0

    def __post_init__(self) -> None:
        for name in ("alpha", "beta"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"{name}: expected a float, got {type(value).__name__}")
        _check_law_params(self.alpha, self.beta, self.form, self.threshold_on, self.max_correction)
        _check_heading(self.heading_gain, self.max_heading_rate)

    def replace(self, **changes: Any) -> AdmittanceLaw:
        """A copy with some settings changed (validated; an unknown name is a
        :class:`ConfigError` naming it): ``law.replace(beta=30.0)``."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The settings as a plain dict (a checkpoint's ``law`` block)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "law") -> AdmittanceLaw:
        """The law from a ``law`` block (a checkpoint's, a TOML table); unknown keys and
        wrong types are a :class:`ConfigError` naming ``where.key``."""
        return from_dict(cls, data, _where=where)

    @property
    def slope(self) -> float:
        """``1 / beta`` [(m/s)/N]: correction per newton above the threshold, both forms."""
        return 1.0 / self.beta

    @property
    def jump_at_threshold(self) -> float:
        """Correction magnitude just above the threshold [m/s]: ``2 alpha / beta`` or 0.

        (Before any ``max_correction`` clipping.)
        """
        return 2.0 * self.alpha / self.beta if self.form == "paper" else 0.0

    def correction_xy(self, force: Any, alpha: Any = None, beta: Any = None) -> Any:
        """The horizontal correction ``[dvx, dvy]`` [m/s], shape (..., 2).

        Args:
            force: (..., 2) or (..., 3) external trunk force [N] in the frame the
                command is expressed in (trunk frame: pass ``force_body``). NumPy
                input must be finite (:class:`InputError` otherwise); torch input is
                not checked (that would synchronise a GPU).
            alpha, beta: per-robot values (shape ``force.shape[:-1]``) in place of the
                law's own (an impedance-conditioned policy's draws), or ``None``.
        """
        f = _as_float(force, "force")
        if not _is_torch(f) and not np.isfinite(f).all():
            raise InputError(f"force: expected finite values [N], got {f!r}")
        if alpha is None and beta is None:  # the law's own, checked when it was built
            return _correction_of_checked_law(
                f, self.alpha, self.beta, self.form, self.threshold_on, self.max_correction
            )
        return admittance_correction(
            f,
            self.alpha if alpha is None else alpha,
            self.beta if beta is None else beta,
            self.form,
            self.threshold_on,
            self.max_correction,
        )

    def correction(self, force: Any, alpha: Any = None, beta: Any = None) -> Any:
        """The residual command ``a' = [dvx, dvy, dwz]`` for a force; ``dwz = 0`` unless
        the heading option is on (:attr:`heading_gain`).

        Args:
            force: (..., 2) or (..., 3) external trunk force [N] in the frame the
                command is expressed in. The low-level command is in the trunk frame,
                so the controller passes ``estimate.force_body``; the correction comes
                back in that same frame.
            alpha, beta: per-robot values in place of the law's, or ``None``
                (:meth:`correction_xy`).

        Returns:
            (..., 3) ``[dvx, dvy, dwz]`` [m/s, m/s, rad/s], same kind as ``force``.
        """
        xy = self.correction_xy(force, alpha, beta)
        if _is_torch(xy):
            out = xy.new_zeros((*xy.shape[:-1], 3))
        else:
            out = np.zeros((*xy.shape[:-1], 3), dtype=xy.dtype)
        out[..., :2] = xy
        if self.heading_gain > 0:
            f = _like(_as_float(force, "force"), xy)
            out[..., 2] = heading_rate(
                f,
                self.alpha if alpha is None else alpha,
                self.heading_gain,
                self.max_heading_rate,
                self.threshold_on,
            )
        return out

    def reward(self, a_prime: Any, force: Any, alpha: Any = None, beta: Any = None) -> Any:
        """:func:`compliance_reward` with this law as the target; shape ``a_prime.shape[:-1]``.

        ``alpha``, ``beta``: per-robot values in place of the law's, or ``None``."""
        return compliance_reward(
            a_prime,
            force,
            self.alpha if alpha is None else alpha,
            self.beta if beta is None else beta,
            self.form,
            self.threshold_on,
            self.max_correction,
            self.heading_gain,
            self.max_heading_rate,
        )


def residual_command(
    command: np.ndarray, proposal: np.ndarray, limits, apply: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """The residual-command step of the hierarchy, one place for every user (the
    deployed controller, stage-two training, the evaluation controllers).

    ``a'_applied = limit_residual(c, a', limits)`` and ``c* = c + a'_applied``: the
    low level walks on ``c*``, inside the command ranges it was trained on. With
    ``apply`` False the residual is computed and reported as proposed but not applied
    (``c* = c``, an evaluation that records the correction only).

    Args:
        command: ``[..., 3]`` the user's command c = [vx, vy, wz] [m/s, m/s, rad/s].
        proposal: ``[..., 3]`` the residual a' (a policy's or the admittance law's).
        limits: ((vx_lo, vx_hi), (vy_lo, vy_hi), (wz_lo, wz_hi)) or ``None``.
        apply: add the residual to the command.

    Returns:
        ``(residual, final_command)``, each ``[..., 3]``: the residual as applied (as
        proposed when not applied) and c*.
    """
    command = np.asarray(command, dtype=np.float64)
    proposal = np.asarray(proposal, dtype=np.float64)
    if not apply:
        return proposal, command
    applied = limit_residual(command, proposal, limits)
    return applied, command + applied


def limit_residual(command: np.ndarray, residual: np.ndarray, limits) -> np.ndarray:
    """``residual`` cut so that ``command + residual`` stays inside ``limits`` ((3, 2)
    ranges, or ``None``: unchanged). The command itself is the user's and is not
    changed: where it is already outside a range, the residual may bring it back
    toward the range but never pushes it further out (a zero residual stays zero).
    Shapes ``[..., 3]``.

    >>> limit_residual(np.array([1.5, 0, 0]), np.array([1.0, 0, 0]), [(-1, 2)] * 3)
    array([0.5, 0. , 0. ])
    >>> limit_residual(np.array([2.5, 0, 0]), np.zeros(3), [(-1, 2)] * 3)
    array([0., 0., 0.])
    """
    if limits is None:
        return residual
    lim = np.asarray(limits, dtype=np.float64)
    lo = np.minimum(lim[:, 0] - command, 0.0)
    hi = np.maximum(lim[:, 1] - command, 0.0)
    return np.clip(residual, lo, hi)
