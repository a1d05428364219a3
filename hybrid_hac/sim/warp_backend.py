"""MuJoCo Warp physics backend: all robots as the worlds of one batched MJWarp model.

Same contract as :class:`hybrid_hac.sim.backend.MujocoBackend`:
``step(state [N, nstate], control [N, nstep, ncontrol]) -> (states [N, nstep, nstate],
sensordata [N, nstep, nsensordata])`` with the :data:`~hybrid_hac.sim.backend.STATE_SPEC`
and :data:`~hybrid_hac.sim.backend.CONTROL_SPEC` layouts, so the environment's
observations, rewards, disturbances, randomization and terrains are the same code for
both engines.

How it maps the per-robot ``MjModel`` list onto MJWarp (mujoco-warp 4.0):

- One ``mjw.Model`` made by ``mjw.put_model(models[0], batch_sizes=...)``: every field
  in :data:`BATCHED_FIELDS` gets a leading ``nworld`` dimension, one row per robot,
  copied from that robot's ``MjModel`` (randomized trunk mass/inertia/COM and the
  constants ``mj_setConst`` derives from them, geom friction and solref, actuator
  gains). Rows are re-sent only for robots whose model may have changed: those whose
  input state's time differs from the time this backend returned for them (a reset
  writes time 0; ``load_state_dict`` writes another time), and all robots on the
  first call or after :meth:`WarpBackend.sync_models`.
- Height fields: MJWarp keeps one ``hfield_data`` array for all worlds, but it looks
  the height field of a geom up per world (``geom_dataid`` is batched). The backend
  gives every world its own height field slot, so each robot keeps its own terrain
  tile (same grid shape and size for all: a documented limit, checked).
- Everything else must be identical across robots (:data:`SHARED_FIELDS` are checked
  at every sync and raise :class:`~hybrid_hac.errors.ConfigError` naming the field
  and the robot). MJWarp computes in float32 (CPU MuJoCo in float64).

Per call, the initial states and controls are written into device arrays, and the
``nstep`` physics steps (``set_state`` of the controls, ``mjw.step``, ``get_state``
and a copy of ``sensordata`` per step) run with no host round trip; they are captured
once per ``nstep`` into a graph (a CUDA graph on ``cuda``; Warp's CPU graph replay on
``cpu``, which removes the Python cost of MJWarp's many kernel launches: 17x faster
with 3 robots) and replayed. The results come back as numpy arrays (one
device-to-host copy per policy step); :meth:`WarpBackend.torch_views` exposes the same
device buffers as torch tensors (``wp.to_torch``, no copy) for a future GPU-resident
environment.

Parity with CPU MuJoCo (docs/warp_backend.md): with a converged constraint solver the
two agree to float32 precision on flat ground; at the environment's default 4 Newton
iterations each engine stops at its own unconverged solution and trajectories drift
apart by centimetres over a second of contacts.

Contact/constraint capacity is fixed at construction (``nconmax`` contacts and
``njmax`` constraint rows per world); an overflow (contacts dropped) is counted in
``datas[0].warning`` as ``mjWARN_CONTACTFULL`` / ``mjWARN_CNSTRFULL``, as CPU MuJoCo
does, and logged once.

Install: ``pip install "hybrid_hac[gpu]"`` (mujoco-warp, which brings warp-lang).
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from hybrid_hac.errors import ConfigError, InputError
from hybrid_hac.sim.backend import CONTROL_SPEC, STATE_SPEC, StateLayout

if TYPE_CHECKING:
    from hybrid_hac.sim.config import EnvConfig

__all__ = [
    "BATCHED_FIELDS",
    "INSTALL_HINT",
    "SHARED_FIELDS",
    "SHARED_OPTIONS",
    "WarpBackend",
    "make_warp_backend",
]

log = logging.getLogger(__name__)

INSTALL_HINT = 'pip install "hybrid_hac[gpu]"  (or: pip install "mujoco-warp>=4.0")'
"""What to run when ``backend="warp"`` is chosen without MuJoCo Warp installed."""

BATCHED_FIELDS: tuple[str, ...] = (
    "body_mass",
    "body_inertia",
    "body_ipos",
    "body_subtreemass",
    "body_invweight0",
    "dof_invweight0",
    "actuator_acc0",
    "geom_friction",
    "geom_solref",
    "actuator_gainprm",
    "actuator_biasprm",
    "dof_damping",
    "dof_armature",
    "dof_frictionloss",
    "site_pos",
    "site_quat",
)
"""Model fields carried per robot (a row per world): what
:func:`hybrid_hac.sim.randomization.apply_params` writes, and what its
``mj_setConst`` derives from the trunk's mass and inertia and MJWarp uses
(``body_subtreemass``, ``body_invweight0``, ``dof_invweight0``, ``actuator_acc0``).
``dof_length``, ``dof_M0`` and ``light_poscom0`` also change there; MJWarp's dynamics
do not read them."""

SHARED_FIELDS: tuple[str, ...] = (
    "body_pos",
    "body_quat",
    "body_iquat",
    "jnt_range",
    "geom_type",
    "geom_contype",
    "geom_conaffinity",
    "geom_condim",
    "geom_size",
    "geom_solimp",
    "geom_margin",
    "geom_gap",
    "actuator_gear",
    "actuator_forcerange",
    "actuator_ctrlrange",
    "hfield_size",
    "hfield_nrow",
    "hfield_ncol",
)
"""Fields that every robot must share with robot 0 (checked, :class:`ConfigError`
otherwise). Some MJWarp could batch too (add them to :data:`BATCHED_FIELDS` when the
environment randomizes them); the collision types and filters (``geom_type``,
``geom_contype``, ``geom_conaffinity``, ``geom_condim``) and the height-field grid
(``hfield_size``, ``hfield_nrow``, ``hfield_ncol``) it cannot."""

SHARED_OPTIONS: tuple[str, ...] = (
    "timestep",
    "gravity",
    "iterations",
    "ls_iterations",
    "integrator",
    "cone",
    "solver",
    "tolerance",
)
"""``MjModel.opt`` fields that every robot must share (checked)."""

NCONMAX_PLANE = 48
"""Contacts per world on flat ground (a fallen Go1 touches with trunk, thighs and calves)."""
NCONMAX_HFIELD = 128
"""Contacts per world on a height field (a box on a height field makes several)."""

try:  # MuJoCo Warp is an optional dependency (the ``gpu`` extra).
    import mujoco_warp as mjw
    import warp as wp
except ImportError as _err:  # pragma: no cover - exercised by monkeypatching in tests
    mjw = None
    wp = None
    _IMPORT_ERROR: ImportError | None = _err
else:
    _IMPORT_ERROR = None

    @wp.kernel
    def _scatter_rows(
        src: wp.array2d(dtype=wp.float32),
        ids: wp.array(dtype=wp.int32),
        dst: wp.array2d(dtype=wp.float32),
    ):
        """dst[ids[i], j] = src[i, j]: send the rows of the robots that changed."""
        i, j = wp.tid()
        dst[ids[i], j] = src[i, j]


_WARNINGS = (
    # (MJWarp overflow bits, MuJoCo warning it corresponds to)
    ("BROADPHASE", "NARROWPHASE", "HFIELD", "CCD", "EPA_HORIZON"),
    ("NEFC", "NJMAX_NNZ"),
)


def _require_warp() -> None:
    if _IMPORT_ERROR is not None:
        raise ConfigError(
            f"backend='warp' needs MuJoCo Warp, which is not installed ({_IMPORT_ERROR}); "
            f"install it with: {INSTALL_HINT}"
        )


def make_warp_backend(models: list[mujoco.MjModel], cfg: EnvConfig) -> WarpBackend:
    """The backend :class:`~hybrid_hac.sim.env.LocomotionEnv` builds for ``backend="warp"``.

    Args:
        models: one ``MjModel`` per robot (see :class:`WarpBackend`).
        cfg: the environment configuration (``warp_device``: ``"cuda"`` or ``"cpu"``).

    Raises:
        ConfigError: MuJoCo Warp is not installed (the message gives the pip command),
            ``warp_device`` names no available device, or the models differ in
            something MJWarp cannot hold per world.
    """
    _require_warp()
    return WarpBackend(models, device=cfg.warp_device)


class WarpBackend:
    """N robots stepped as the N worlds of one MuJoCo Warp model (module docstring).

    Args:
        models: one ``MjModel`` per robot; same structure; per-robot values allowed in
            :data:`BATCHED_FIELDS` and ``hfield_data``; :data:`SHARED_FIELDS` and
            :data:`SHARED_OPTIONS` equal to robot 0's.
        device: ``"cuda"`` (or ``"cuda:k"``) or ``"cpu"`` (slow, for correctness checks).
        nconmax: contacts per world (default :data:`NCONMAX_PLANE` or
            :data:`NCONMAX_HFIELD`).
        njmax: constraint rows per world (default ``4 nconmax + njnt``: pyramidal
            condim-3 contacts take 4 rows, elliptic ones 3, joint limits one each).
        graph: capture the physics steps of a call into a graph and replay it (a CUDA
            graph on CUDA, Warp's CPU graph on the CPU); ``False`` launches every
            kernel from Python at every call.

    Attributes:
        layout: the :class:`~hybrid_hac.sim.backend.StateLayout` of the state and
            control vectors.
        num_threads: host threads used (1: the device does the work).
        datas: one ``MjData`` whose ``warning`` counters record contact and constraint
            overflows (``mjWARN_CONTACTFULL``, ``mjWARN_CNSTRFULL``) and non-finite
            states (``mjWARN_BADQACC``), as CPU MuJoCo's ``MjData`` do.
        model, data: the ``mjw.Model`` and ``mjw.Data`` on the device.
    """

    name = "warp"

    def __init__(
        self,
        models: list[mujoco.MjModel],
        device: str = "cuda",
        nconmax: int | None = None,
        njmax: int | None = None,
        graph: bool = True,
    ):
        _require_warp()
        if not models:
            raise ConfigError("models: expected at least one MjModel, got none")
        wp.init()
        try:
            self.device = wp.get_device(device)
        except (RuntimeError, ValueError) as e:
            raise ConfigError(
                f"warp_device: {device!r} is not available ({e}); expected 'cuda' on a "
                "machine with an NVIDIA GPU, or 'cpu'"
            ) from e
        m0 = models[0]
        self.models = models
        self.num_worlds = n = len(models)
        self.num_threads = 1
        self.layout = StateLayout.from_model(m0)
        self.nsensordata = m0.nsensordata
        self.datas = [mujoco.MjData(m0)]
        self.use_graph = graph
        nplain = 1 + m0.nq + m0.nv + m0.na
        if self.layout.nstate != nplain:
            raise ConfigError(
                f"models: STATE_SPEC holds {self.layout.nstate} numbers, expected time, "
                f"qpos, qvel and act only ({nplain}): plugin, history or plastic state is "
                "not supported by the warp backend"
            )
        self._ref = {f: np.array(getattr(m0, f)) for f in SHARED_FIELDS}
        self._ref_opt = {f: np.array(getattr(m0.opt, f)) for f in SHARED_OPTIONS}
        sizes = _size_signature(m0)
        for i, m in enumerate(models):
            if _size_signature(m) != sizes:
                raise ConfigError(
                    f"models[{i}]: sizes {_size_signature(m)} differ from robot 0's {sizes}; "
                    "the warp backend needs one model structure for all robots"
                )
        # numpy views into each robot's MjModel, taken once: reading them at every sync
        # is then a stack of views rather than thousands of attribute look-ups.
        per_robot = BATCHED_FIELDS + SHARED_FIELDS + (("hfield_data",) if m0.nhfield else ())
        self._views = {f: [getattr(m, f) for m in models] for f in per_robot}
        self._opts = [m.opt for m in models]

        self._hfield_geoms = np.flatnonzero(m0.geom_type == mujoco.mjtGeom.mjGEOM_HFIELD)
        if m0.nhfield > 1 or (m0.nhfield == 1 and len(self._hfield_geoms) != 1):
            raise ConfigError(
                f"models: the warp backend gives each robot one terrain height field; got "
                f"nhfield={m0.nhfield} used by {len(self._hfield_geoms)} geoms (expected 1 and 1)"
            )
        if nconmax is None:
            nconmax = NCONMAX_HFIELD if m0.nhfield else NCONMAX_PLANE
        if njmax is None:
            njmax = 4 * nconmax + m0.njnt
        self.nconmax, self.njmax = nconmax, njmax

        with wp.ScopedDevice(self.device):
            self.model = mjw.put_model(m0, batch_sizes={f: n for f in BATCHED_FIELDS})
            # The solver stops at opt.iterations by design (EnvConfig.solver_iterations);
            # overflows are read from data.overflow and reported through logging.
            self.model.opt.warn_overflow = 0
            if m0.nhfield:
                self._per_world_hfields(m0)
            self.data = mjw.make_data(m0, nworld=n, nconmax=nconmax, njmax=njmax)
            self._flat = {f: _float_rows(getattr(self.model, f), n) for f in BATCHED_FIELDS}
            self._active = wp.ones(n, dtype=bool)
            self._state_in = wp.zeros((n, self.layout.nstate), dtype=wp.float32)
        self._bufs: dict[int, tuple[Any, Any, Any]] = {}
        self._graphs: dict[int, Any] = {}
        self._last_time = np.full(n, np.nan)
        self._state_out: np.ndarray | None = None
        self._sens_out: np.ndarray | None = None
        self._reported: set[str] = set()
        self.sync_models()

    # ------------------------------------------------------------------ API
    def step(self, state: np.ndarray, control: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance every robot ``control.shape[1]`` physics steps.

        Args:
            state: [N, nstate] initial states (float64, :data:`STATE_SPEC`).
            control: [N, nstep, ncontrol] controls per physics step (:data:`CONTROL_SPEC`).

        Returns:
            ``(states [N, nstep, nstate], sensordata [N, nstep, nsensordata])`` float64
            numpy arrays: the state after each physics step and the sensors computed
            in it (at the state before it), as ``mujoco.rollout``; reused by the next
            call.

        Robots whose ``state`` time differs from the time this backend returned for
        them last (a reset, a restored checkpoint) first get their model rows re-sent.
        """
        n, nstep = control.shape[0], control.shape[1]
        if state.shape != (self.num_worlds, self.layout.nstate) or control.shape != (
            self.num_worlds,
            nstep,
            self.layout.ncontrol,
        ):
            raise InputError(
                f"step: expected state ({self.num_worlds}, {self.layout.nstate}) and control "
                f"({self.num_worlds}, nstep, {self.layout.ncontrol}); got {state.shape} and "
                f"{control.shape}"
            )
        t = self.layout.time
        changed = np.flatnonzero(~(state[:, t] == self._last_time))
        if len(changed):
            self._sync(changed)
        ctrl_in, state_out, sens_out = self._buffers(nstep)
        self._state_in.assign(np.ascontiguousarray(state, dtype=np.float32))
        ctrl_in.assign(np.ascontiguousarray(control.transpose(1, 0, 2), dtype=np.float32))
        with wp.ScopedDevice(self.device):
            if self.use_graph:
                g = self._graphs.get(nstep)
                if g is None:
                    self._launch(nstep)  # loads every module before the capture
                    with wp.ScopedCapture(device=self.device) as cap:
                        self._launch(nstep)
                    g = self._graphs[nstep] = cap.graph
                wp.capture_launch(g)
            else:
                self._launch(nstep)
        if self._state_out is None or self._state_out.shape[:2] != (n, nstep):
            self._state_out = np.empty((n, nstep, self.layout.nstate))
            self._sens_out = np.empty((n, nstep, self.nsensordata))
        self._state_out[:] = state_out.numpy().transpose(1, 0, 2)
        self._sens_out[:] = sens_out.numpy().transpose(1, 0, 2)
        self._last_time = self._state_out[:, -1, t].copy()
        self._check_overflow()
        return self._state_out, self._sens_out

    def sync_models(self, ids: np.ndarray | None = None) -> None:
        """Send the per-robot fields of ``ids`` (default: all robots) to the device.

        :meth:`step` does this by itself for robots that were reset; call it after
        changing a robot's ``MjModel`` in the middle of an episode.

        Raises:
            ConfigError: a robot's model differs from robot 0's in a field the warp
                backend cannot hold per robot (:data:`SHARED_FIELDS`, sizes, options).
        """
        self._sync(np.arange(self.num_worlds) if ids is None else np.asarray(ids, np.int64))

    def torch_views(self, nstep: int) -> dict[str, Any]:
        """Torch tensors on the device's memory (``wp.to_torch``, no copy), for ``nstep``.

        Returns:
            ``state_in`` [N, nstate] (written by :meth:`step` from its ``state``),
            ``control`` [nstep, N, ncontrol], ``states`` [nstep, N, nstate],
            ``sensordata`` [nstep, N, nsensordata]; float32, time-major. A GPU-resident
            environment can fill ``state_in``/``control`` and read ``states``/``sensordata``
            in place around :meth:`launch` with no host copies.
        """
        ctrl_in, state_out, sens_out = self._buffers(nstep)
        return {
            "state_in": wp.to_torch(self._state_in),
            "control": wp.to_torch(ctrl_in),
            "states": wp.to_torch(state_out),
            "sensordata": wp.to_torch(sens_out),
        }

    def launch(self, nstep: int) -> None:
        """Run ``nstep`` physics steps from the device buffers of :meth:`torch_views`
        (no host copies, no model sync: call :meth:`sync_models` after resets)."""
        self._buffers(nstep)
        with wp.ScopedDevice(self.device):
            self._launch(nstep)

    def close(self) -> None:
        """Release the device buffers and graphs."""
        self._graphs.clear()
        self._bufs.clear()

    # ------------------------------------------------------------- internals
    def _per_world_hfields(self, m0: mujoco.MjModel) -> None:
        """Give each world its own copy of the (single) height field."""
        n = self.num_worlds
        m = self.model
        size = int(m0.hfield_nrow[0] * m0.hfield_ncol[0])
        self._hfield_rows = size
        m.hfield_data = wp.zeros(n * size, dtype=wp.float32)
        m.hfield_adr = wp.array(np.arange(n, dtype=np.int32) * size, dtype=wp.int32)
        m.hfield_nrow = wp.array(np.full(n, m0.hfield_nrow[0], np.int32), dtype=wp.int32)
        m.hfield_ncol = wp.array(np.full(n, m0.hfield_ncol[0], np.int32), dtype=wp.int32)
        m.hfield_size = wp.array(np.tile(m0.hfield_size[0], (n, 1)), dtype=wp.vec4)
        dataid = np.tile(m0.geom_dataid, (n, 1)).astype(np.int32)
        dataid[:, self._hfield_geoms[0]] = np.arange(n)
        m.geom_dataid = wp.array(dataid, dtype=wp.int32)
        m.nhfield = n
        m.nhfielddata = n * size

    def _sync(self, ids: np.ndarray) -> None:
        self._check_shared(ids)
        k = len(ids)
        views = self._views
        with wp.ScopedDevice(self.device):
            wid = wp.array(ids.astype(np.int32), dtype=wp.int32)
            for f, dst in self._flat.items():
                rows = np.stack([views[f][i] for i in ids]).reshape(k, -1)
                src = wp.array(rows.astype(np.float32), dtype=wp.float32)
                wp.launch(_scatter_rows, dim=(k, dst.shape[1]), inputs=[src, wid, dst])
            if "hfield_data" in views:
                rows = np.stack([views["hfield_data"][i] for i in ids]).astype(np.float32)
                dst = self.model.hfield_data.reshape((self.num_worlds, self._hfield_rows))
                src = wp.array(rows, dtype=wp.float32)
                wp.launch(_scatter_rows, dim=(k, self._hfield_rows), inputs=[src, wid, dst])

    def _check_shared(self, ids: np.ndarray) -> None:
        """Raise if a robot of ``ids`` differs from robot 0 in what is not per robot."""
        views, k = self._views, len(ids)
        for f, ref in self._ref.items():
            vals = np.stack([views[f][i] for i in ids]).reshape(k, -1)
            bad = np.flatnonzero(~(vals == ref.reshape(1, -1)).all(axis=1))
            if len(bad):
                raise ConfigError(
                    f"models[{ids[bad[0]]}].{f}: differs from robot 0's; the warp backend "
                    f"holds only {', '.join(BATCHED_FIELDS)} and the height-field data per "
                    "robot (see docs/warp_backend.md)"
                )
        opts = self._opts
        for f, ref in self._ref_opt.items():
            vals = np.array([getattr(opts[i], f) for i in ids]).reshape(k, -1)
            bad = np.flatnonzero(~(vals == ref.reshape(1, -1)).all(axis=1))
            if len(bad):
                raise ConfigError(
                    f"models[{ids[bad[0]]}].opt.{f}: differs from robot 0's; physics "
                    "options are shared by all robots in the warp backend"
                )

    def _buffers(self, nstep: int) -> tuple[Any, Any, Any]:
        b = self._bufs.get(nstep)
        if b is None:
            n, lay = self.num_worlds, self.layout
            with wp.ScopedDevice(self.device):
                b = (
                    wp.zeros((nstep, n, lay.ncontrol), dtype=wp.float32),
                    wp.zeros((nstep, n, lay.nstate), dtype=wp.float32),
                    wp.zeros((nstep, n, self.nsensordata), dtype=wp.float32),
                )
            self._bufs[nstep] = b
        return b

    def _launch(self, nstep: int) -> None:
        """The device work of one call; graph-capturable (no host reads, no allocation)."""
        m, d, act = self.model, self.data, self._active
        ctrl_in, state_out, sens_out = self._bufs[nstep]
        mjw.set_state(m, d, self._state_in, STATE_SPEC, act)
        # Each call starts the solver from zero, as MujocoBackend's initial_warmstart.
        d.qacc_warmstart.zero_()
        d.overflow.zero_()
        for k in range(nstep):
            mjw.set_state(m, d, ctrl_in[k], CONTROL_SPEC, act)
            mjw.step(m, d)
            mjw.get_state(m, d, state_out[k], STATE_SPEC, act)
            wp.copy(sens_out[k], d.sensordata)

    def _check_overflow(self) -> None:
        flags = int(np.bitwise_or.reduce(self.data.overflow.numpy()))
        warn = self.datas[0].warning
        O = mjw.OverflowType
        for names, code in zip(
            _WARNINGS, (mujoco.mjtWarning.mjWARN_CONTACTFULL, mujoco.mjtWarning.mjWARN_CNSTRFULL)
        ):
            hit = [s for s in names if flags & int(getattr(O, s))]
            if hit:
                warn[code].number += 1
                key = "+".join(hit)
                if key not in self._reported:
                    self._reported.add(key)
                    log.warning(
                        "MuJoCo Warp overflow %s (nconmax=%d, njmax=%d per world): contacts "
                        "or constraints were dropped; raise nconmax/njmax",
                        key,
                        self.nconmax,
                        self.njmax,
                    )
        bad = ~np.isfinite(self._state_out[:, -1]).all(axis=1)
        if bad.any():
            warn[mujoco.mjtWarning.mjWARN_BADQACC].number += int(bad.sum())


def _size_signature(m: mujoco.MjModel) -> tuple[int, ...]:
    return (
        m.nq, m.nv, m.nu, m.na, m.nbody, m.njnt, m.ngeom, m.nsite, m.nsensordata,
        m.nhfield, m.nhfielddata,
    )  # fmt: skip


def _float_rows(a: Any, n: int) -> Any:
    """A [n, k] float32 alias of a batched model field (float or float vectors)."""
    width = int(np.prod(a.shape[1:])) * (a.dtype._length_ if hasattr(a.dtype, "_length_") else 1)
    if not a.is_contiguous or a.shape[0] != n:
        raise ConfigError(f"internal: batched field of shape {a.shape} is not [{n}, ...]")
    return wp.array(ptr=a.ptr, dtype=wp.float32, shape=(n, width), device=a.device)
