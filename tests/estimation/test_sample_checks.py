"""``ProprioSample.problems``: its quick test for the common case against the check
field by field, on the edges where the two could part (huge values, a norm at the
tolerance, a clock that is not a number)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hybrid_hac.estimation.types import ProprioSample


def _good() -> ProprioSample:
    return ProprioSample(
        joint_pos=np.linspace(-1.0, 1.0, 12),
        joint_vel=np.zeros(12),
        joint_torque=np.full(12, 2.0),
        gyro=np.array([0.1, -0.2, 0.3]),
        accel=np.array([0.0, 0.0, 9.81]),
        quat_wxyz=np.array([1.0, 0.0, 0.0, 0.0]),
        timestamp=1.0,
    )


def _norm_quat(norm: float) -> np.ndarray:
    return np.array([0.6, 0.8, 0.0, 0.0]) * norm


CASES = {
    "good": {},
    "no clock": {"timestamp": None},
    "integer joints": {"joint_pos": np.arange(12)},
    "huge but finite": {"joint_torque": np.full(12, 1e308)},
    "NaN": {"joint_vel": np.full(12, np.nan)},
    "inf": {"gyro": np.array([0.0, -np.inf, 0.0])},
    "inf and -inf": {"accel": np.array([np.inf, -np.inf, 0.0])},
    "norm inside the tolerance": {"quat_wxyz": _norm_quat(1.0 + 0.999e-3)},
    "norm at the tolerance (rounding decides; both the same)": {
        "quat_wxyz": _norm_quat(1.0 + 1e-3)
    },
    "norm outside the tolerance": {"quat_wxyz": _norm_quat(1.0 - 1.001e-3)},
    "wrong shape": {"gyro": np.zeros(4)},
    "a clock that is NaN": {"timestamp": float("nan")},
    "a clock that is text": {"timestamp": "now"},
    "contacts of a wrong shape": {"contacts": np.ones(3)},
    "contacts": {"contacts": np.array([1, 0, 1, 1])},
}


@pytest.mark.parametrize("case", CASES, ids=list(CASES))
def test_the_quick_test_never_changes_the_answer(case, monkeypatch):
    sample = dataclasses.replace(_good(), **CASES[case])
    quick = sample.problems()
    monkeypatch.setattr(ProprioSample, "_plainly_usable", lambda self, tol: False)
    assert quick == sample.problems()
    expect_ok = case in (
        "good", "no clock", "integer joints", "huge but finite",
        "norm inside the tolerance", "contacts",
    )  # fmt: skip
    if not case.startswith("norm at"):
        assert (quick == []) == expect_ok, quick
