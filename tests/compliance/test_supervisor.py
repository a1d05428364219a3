"""The supervisor under injected faults: timings to the step, causes, no chatter."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid_hac.compliance import (
    Flag,
    Mode,
    StreamMonitor,
    Supervisor,
    SupervisorConfig,
    Transition,
)
from hybrid_hac.errors import ConfigError, InputError
from hybrid_hac.estimation.types import ForceEstimate, ProprioSample

DT = 0.02
A_PRIME = np.array([0.3, -0.1, 0.0])


def est(fx: float = 0.0, fy: float = 0.0, fz: float = 0.0, healthy: bool = True, source=""):
    f = np.array([fx, fy, fz], dtype=float)
    return ForceEstimate(force_world=f.copy(), force_body=f, healthy=healthy, source=source)


def make(**overrides) -> Supervisor:
    overrides.setdefault("initial_mode", Mode.LEARNED)
    return Supervisor(SupervisorConfig(**overrides))


def step(sup, k, learned=None, observer=None, ok=True, fresh=True, policy=A_PRIME):
    """Step ``k`` at t = k * DT; healthy agreeing estimates by default."""
    learned = est(20.0) if learned is None else learned
    observer = est(20.0) if observer is None else observer
    return sup.step(learned, observer, ok, fresh, policy, t=k * DT)


def test_all_healthy_stays_learned():
    sup = make()
    for k in range(100):
        d = step(sup, k)
        assert d.mode is Mode.LEARNED and d.force_source == "learned"
        assert d.disagreement == 0.0 and not d.changed
    assert list(sup.transitions) == []


def test_warm_up_from_initial_mode_takes_the_recovery_dwell():
    sup = make(initial_mode=Mode.NO_COMPLIANCE)  # the default warm-up
    modes = [step(sup, k).mode for k in range(40)]
    # Clean from t = 0; 0.5 s = 25 steps: LEARNED at step 25, not at 24.
    assert modes[:25] == [Mode.NO_COMPLIANCE] * 25
    assert modes[25:] == [Mode.LEARNED] * 15
    assert list(sup.transitions) == [
        Transition(
            25 * DT,
            Mode.NO_COMPLIANCE,
            Mode.LEARNED,
            "recovered: conditions for learned held for 0.5 s",
        )
    ]


def test_nan_learned_estimate_leaves_learned_in_the_same_step():
    sup = make()
    for k in range(10):
        step(sup, k)
    d = step(sup, 10, learned=est(math.nan))
    assert d.mode is Mode.ANALYTIC and d.changed
    assert d.force_source == "observer"
    assert Flag.LEARNED_UNUSABLE in d.flags
    assert math.isnan(d.disagreement)
    (tr,) = sup.transitions
    assert (tr.t, tr.from_mode, tr.to_mode) == (10 * DT, Mode.LEARNED, Mode.ANALYTIC)
    assert "learned estimate force_body: holds NaN or inf" in tr.cause


@pytest.mark.parametrize(
    ("learned", "policy", "cause"),
    [
        (est(20.0, healthy=False), A_PRIME, "learned estimate unhealthy"),
        (est(350.0), A_PRIME, "exceeds the bound 300.0 N"),
        (None, np.array([np.nan, 0.0, 0.0]), "policy output: holds NaN or inf"),
        (None, np.array([2.4, -3.1, 0.0]), "|a'_y| = 3.100 m/s exceeds the bound 3.0 m/s"),
        (None, np.array([0.0, 0.0, -3.5]), "|a'_wz| = 3.500 rad/s exceeds"),
        (None, np.zeros(2), "policy output: expected shape (3,), got (2,)"),
    ],
)
def test_unusable_learned_path_falls_to_analytic_immediately(learned, policy, cause):
    sup = make()
    step(sup, 0)
    d = step(sup, 1, learned=learned, policy=policy)
    assert d.mode is Mode.ANALYTIC and d.force_source == "observer"
    assert cause in sup.transitions[-1].cause
    assert sup.transitions[-1].t == pytest.approx(DT)


def test_the_policy_output_bound_is_the_box_stage_two_trains_in():
    # (2.5, 2.5, 2.5): every entry inside +-3 (the training cut), |a'_xy| = 3.54 > 3.
    sup = make()
    for k in range(40):
        d = step(sup, k, policy=np.array([2.5, 2.5, 2.5]))
    assert d.mode is Mode.LEARNED and list(sup.transitions) == []


def test_disagreement_switches_to_analytic_after_the_dwell_not_before():
    sup = make()
    for k in range(10):
        step(sup, k)
    # From step 10 (t = 0.2 s) the learned estimate is 15 N off: (35, 0) vs (20, 0),
    # above the tolerance (10 N) but below the immediate threshold (20 N).
    modes, flags = {}, {}
    for k in range(10, 20):
        d = step(sup, k, learned=est(35.0))
        modes[k], flags[k] = d.mode, d.flags
        assert d.disagreement == pytest.approx(15.0)
    # dwell 0.1 s = 5 steps: still LEARNED at steps 10..14 (flagged), ANALYTIC from 15.
    assert all(modes[k] is Mode.LEARNED and Flag.DISAGREEMENT in flags[k] for k in range(10, 15))
    assert all(modes[k] is Mode.ANALYTIC for k in range(15, 20))
    (tr,) = sup.transitions
    assert tr.t == pytest.approx(0.3)
    assert tr.cause == (
        "estimators disagree for 0.100 s: 15.0 N > 10.0 N at the onset, 15.0 N now, "
        "not yet below 8.0 N"
    )
    assert step(sup, 20, learned=est(35.0)).force_source == "observer"  # trust the model


def test_large_disagreement_leaves_learned_in_the_same_step():
    sup = make()
    for k in range(10):
        step(sup, k)
    d = step(sup, 10, learned=est(40.0))  # 20 N off: >= immediate_disagreement
    assert d.mode is Mode.ANALYTIC and d.changed
    assert sup.transitions[-1].cause == "estimators disagree by 20.0 N >= 20.0 N"
    assert d.force_source == "observer"


def test_recovery_to_learned_only_after_the_recovery_dwell():
    sup = make()
    for k in range(0, 10):
        step(sup, k, learned=est(40.0))
    assert sup.mode is Mode.ANALYTIC
    # Fault clears at step 10 (t = 0.2 s): back to LEARNED at step 35 (0.5 s), not 34.
    for k in range(10, 35):
        d = step(sup, k)
        assert d.mode is Mode.ANALYTIC and Flag.RECOVERING in d.flags, k
    d = step(sup, 35)
    assert d.mode is Mode.LEARNED and d.changed
    assert [(t.from_mode, t.to_mode) for t in sup.transitions] == [
        (Mode.LEARNED, Mode.ANALYTIC),
        (Mode.ANALYTIC, Mode.LEARNED),
    ]
    assert sup.transitions[1].t == pytest.approx(0.7)
    assert sup.transitions[1].cause.startswith("recovered")


def test_relapse_during_recovery_restarts_the_clock():
    sup = make()
    for k in range(10):
        step(sup, k, learned=est(40.0))
    for k in range(10, 30):
        step(sup, k)  # 20 clean steps
    step(sup, 30, learned=est(40.0))  # one disagreeing step (too short to matter on its own)
    for k in range(31, 56):  # 25 steps: 0.48 s clean again, not enough
        assert step(sup, k).mode is Mode.ANALYTIC, k
    assert step(sup, 56).mode is Mode.LEARNED  # 0.5 s after step 31


def test_flicker_around_the_tolerance_does_not_chatter():
    sup = make()
    # 9 N / 11 N alternating around the 10 N tolerance: the trigger enters at 11 N and
    # leaves only below 8 N, so it is one disagreement episode -> one switch, then stay.
    for k in range(250):
        step(sup, k, learned=est(20.0 + (11.0 if k % 2 else 9.0)))
    assert len(sup.transitions) == 1
    assert sup.transitions[0].to_mode is Mode.ANALYTIC
    assert sup.transitions[0].t == pytest.approx(6 * DT)  # entered at step 1, + 5 steps


def test_brief_spikes_do_not_leave_learned():
    sup = make()
    # 15 N spikes for 2 steps out of every 6 (0.04 s < 0.1 s dwell), agreeing otherwise.
    for k in range(300):
        off = 15.0 if k % 6 in (0, 1) else 0.0
        assert step(sup, k, learned=est(20.0 + off)).mode is Mode.LEARNED
    assert list(sup.transitions) == []


def test_intermittent_fault_never_recovers_to_learned():
    sup = make()
    # NaN learned estimate one step in every 20 (0.4 s apart < 0.5 s recovery dwell).
    modes = [step(sup, k, learned=est(math.nan) if k % 20 == 0 else None).mode for k in range(200)]
    assert modes[0] is Mode.ANALYTIC
    assert Mode.LEARNED not in modes
    assert len(sup.transitions) == 1


def test_stale_stream_goes_safe_after_the_timeout_bad_sample_at_once():
    sup = make()
    for k in range(10):
        step(sup, k)
    modes = [step(sup, k, fresh=False).mode for k in range(10, 20)]
    # Stale from t = 0.2 s: no correction on stale data at once (NO_COMPLIANCE at
    # steps 10..14), SAFE from step 15 (timeout 0.1 s).
    assert modes == [Mode.NO_COMPLIANCE] * 5 + [Mode.SAFE] * 5
    assert sup.transitions[-1].cause == "proprioception stale for 0.100 s (timeout 0.1 s)"
    d = step(sup, 20, fresh=False)
    assert d.force_source is None and Flag.STALE_SAMPLE in d.flags

    sup2 = make()
    step(sup2, 0)
    d = step(sup2, 1, ok=False)
    assert d.mode is Mode.SAFE and Flag.BAD_SAMPLE in d.flags
    assert sup2.transitions[-1].cause == "bad proprioception sample"
    # Recovery from SAFE straight to LEARNED after 0.5 s of good, fresh samples.
    modes = [step(sup2, k).mode for k in range(2, 30)]
    assert modes == [Mode.SAFE] * 25 + [Mode.LEARNED] * 3


def test_observer_unhealthy_learned_fine_is_learned_without_cross_check():
    sup = make()
    step(sup, 0)
    d = step(sup, 1, observer=est(healthy=False))
    assert d.mode is Mode.LEARNED and not d.changed
    assert Flag.NO_CROSS_CHECK in d.flags and Flag.OBSERVER_UNUSABLE in d.flags
    assert d.reason == "learned path usable; no cross-check"

    strict = make(require_cross_check=True)
    step(strict, 0)
    d = step(strict, 1, observer=est(healthy=False))
    assert d.mode is Mode.ANALYTIC and d.force_source == "learned"
    assert Flag.NO_CROSS_CHECK in d.flags
    assert strict.transitions[-1].cause.startswith("no cross-check: observer estimate unhealthy")


def test_both_estimators_unusable_is_no_compliance():
    sup = make()
    step(sup, 0)
    d = step(sup, 1, learned=est(math.inf), observer=est(400.0))
    assert d.mode is Mode.NO_COMPLIANCE and d.force_source is None
    assert "both estimators unusable" in sup.transitions[-1].cause
    assert "observer: force_body: |f| = 400.0 N exceeds the bound 300.0 N" in d.reason


def test_missing_estimates_and_no_policy():
    sup = make(initial_mode=Mode.ANALYTIC)
    for k in range(60):
        d = step(sup, k, policy=None)
        assert d.mode is Mode.ANALYTIC and d.force_source == "observer"
        assert Flag.NO_POLICY in d.flags
    assert list(sup.transitions) == []
    assert "no learned policy" in d.reason
    d = sup.step(None, None, True, True, None, t=60 * DT)
    assert d.mode is Mode.NO_COMPLIANCE
    assert "learned: missing; observer: missing" in d.reason


def test_disagreement_axes():
    # A 15 N vertical disagreement is ignored on "xy" (default), not on "xyz".
    for axes, expected in (("xy", Mode.LEARNED), ("xyz", Mode.ANALYTIC)):
        sup = make(disagreement_axes=axes)
        for k in range(10):
            d = step(sup, k, learned=est(20.0, 0.0, 15.0))
        assert d.mode is expected
        assert d.disagreement == pytest.approx(0.0 if axes == "xy" else 15.0)


def test_initial_mode_from_its_value():
    assert SupervisorConfig(initial_mode="analytic").initial_mode is Mode.ANALYTIC
    assert Supervisor(SupervisorConfig()).mode is Mode.NO_COMPLIANCE


def test_time_must_not_go_back():
    sup = make()
    step(sup, 5)
    with pytest.raises(InputError, match="t: expected non-decreasing time"):
        step(sup, 4)
    with pytest.raises(InputError, match="t: expected a finite time"):
        sup.step(est(), est(), True, True, A_PRIME, t=math.nan)
    sup.reset()
    assert step(sup, 0).mode is Mode.LEARNED and list(sup.transitions) == []


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"disagreement_tolerance": 0.0}, "disagreement_tolerance: expected a finite value > 0"),
        ({"agreement_tolerance": 12.0}, "agreement_tolerance: expected <= disagreement_tol"),
        ({"disagreement_dwell": -0.1}, r"disagreement_dwell: expected a finite duration >= 0"),
        ({"disagreement_axes": "z"}, "disagreement_axes: expected 'xy' or 'xyz'"),
        ({"max_identical_samples": 0}, "max_identical_samples: expected None or an int >= 1"),
        ({"dt": math.nan}, "dt: expected a finite value > 0"),
        ({"initial_mode": "learned_"}, "initial_mode: expected one of"),
    ],
)
def test_config_errors_name_the_field(overrides, match):
    with pytest.raises(ConfigError, match=match):
        SupervisorConfig(**overrides)


@settings(max_examples=150, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.sampled_from([0.0, 5.0, 9.0, 11.0, 20.0, math.nan]),  # learned offset [N]
            st.sampled_from([True, True, False]),  # observer healthy
            st.sampled_from([True, True, True, False]),  # sample fresh
            st.sampled_from([True, True, True, True, False]),  # sample ok
        ),
        min_size=1,
        max_size=150,
    )
)
def test_property_modes_follow_the_script(script):
    """Never LEARNED on a step with a bad learned path; SAFE on every bad sample; an
    upward switch to a mode only after that mode's conditions held for the dwell."""
    sup = make()
    dwell_steps = round(sup.config.recovery_dwell / DT)
    # Necessary conditions, computed here independently of the supervisor.
    good = {Mode.SAFE: [], Mode.NO_COMPLIANCE: [], Mode.ANALYTIC: [], Mode.LEARNED: []}
    for k, (offset, obs_ok, fresh, ok) in enumerate(script):
        learned = est(20.0 + offset)
        d = step(sup, k, learned=learned, observer=est(20.0, healthy=obs_ok), ok=ok, fresh=fresh)
        learned_ok = not math.isnan(offset)
        good[Mode.SAFE].append(True)
        good[Mode.NO_COMPLIANCE].append(ok and fresh)
        good[Mode.ANALYTIC].append(ok and fresh and (learned_ok or obs_ok))
        agree = offset <= 9.0 or not obs_ok  # 11 and 20 N always start a disagreement
        good[Mode.LEARNED].append(good[Mode.ANALYTIC][-1] and learned_ok and agree)
        if not learned_ok or not ok:
            assert d.mode is not Mode.LEARNED
        if not ok:
            assert d.mode is Mode.SAFE
        if not (learned_ok or obs_ok):
            assert d.mode.rank <= Mode.NO_COMPLIANCE.rank
        if d.changed and d.mode.rank > sup.transitions[-1].from_mode.rank:
            assert k >= dwell_steps  # climbing needs a full dwell of history
            assert all(good[d.mode][k - dwell_steps : k + 1])
        if d.changed:
            assert sup.transitions[-1].t == k * DT and sup.transitions[-1].cause


def _random_sample(r: np.random.Generator, timestamp=None) -> ProprioSample:
    """A level, upright sample with random joint readings from ``r``."""
    return ProprioSample(
        joint_pos=r.normal(size=12),
        joint_vel=r.normal(size=12),
        joint_torque=r.normal(size=12),
        gyro=r.normal(size=3),
        accel=np.array([0.0, 0.0, 9.81]),
        quat_wxyz=np.array([1.0, 0.0, 0.0, 0.0]),
        timestamp=timestamp,
    )


def test_stream_monitor_without_timestamps_judges_contents_and_warns_when_blind(caplog):
    def sample(seed):
        return _random_sample(np.random.default_rng(seed))

    mon = StreamMonitor(max_identical_samples=2)
    assert [mon.update(sample(k)).fresh for k in range(5)] == [True] * 5
    assert [mon.update(sample(9)).fresh for _ in range(4)] == [True, True, False, False]
    blind = StreamMonitor(max_identical_samples=None)
    assert all(blind.update(sample(9)).fresh for _ in range(3))
    assert caplog.text.count("a frozen stream cannot be detected") == 1


def test_stream_monitor_timestamps_and_frozen_contents():
    rng = np.random.default_rng(0)

    def sample(t, seed=None):
        return _random_sample(np.random.default_rng(seed) if seed is not None else rng, t)

    mon = StreamMonitor.from_config(SupervisorConfig(max_identical_samples=3))
    assert mon.update(sample(0.0)).fresh
    assert mon.update(sample(0.02)).fresh
    s = mon.update(sample(0.02))  # timestamp did not advance
    assert not s.fresh and not s.timestamp_advanced and "did not advance" in s.reason
    # A driver re-sending the same buffer with fresh timestamps: frozen at the 3rd repeat.
    frozen = [mon.update(sample(0.04 + 0.02 * i, seed=7)) for i in range(5)]
    assert [s.identical_count for s in frozen] == [0, 1, 2, 3, 4]
    assert [s.fresh for s in frozen] == [True, True, True, False, False]
    assert frozen[3].reason == "3 consecutive identical samples (limit 3)"
    assert mon.update(sample(1.0)).fresh  # a new sample ends it

    # With contents not compared only timestamps count.
    loose = StreamMonitor(max_identical_samples=None)
    assert all(loose.update(sample(0.02 * i, seed=1)).fresh for i in range(20))

    # Wired to the supervisor: a frozen stream is SAFE 0.1 s after it stops being fresh.
    sup = make()
    mon = StreamMonitor.from_config(sup.config)
    modes = []
    for k in range(30):
        smp = sample(k * DT) if k < 10 else sample(k * DT, seed=3)  # frozen from step 10
        status = mon.update(smp)
        modes.append(step(sup, k, ok=not smp.problems(), fresh=status.fresh).mode)
    # Steps 11.. are repeats; the 5th repeat (step 15) is not fresh; SAFE 0.1 s later.
    assert modes.index(Mode.SAFE) == 20


def test_a_disagreement_in_the_hysteresis_band_says_both_numbers():
    """32 N against the observer's 20 N (12 N off, above the 10 N tolerance) once, then
    29 N (9 N off: between the 8 N agreement tolerance and 10 N) for the dwell: the
    cause names the onset above 10 N and the 9 N now, so the numbers never contradict
    the words."""
    sup = make()
    for k in range(10):
        step(sup, k)
    step(sup, 10, learned=est(32.0))
    for k in range(11, 17):
        d = step(sup, k, learned=est(29.0))
    assert d.mode is Mode.ANALYTIC
    cause = sup.transitions[-1].cause
    assert "12.0 N > 10.0 N at the onset" in cause and "9.0 N now" in cause, cause
