"""The random streams derived from one seed are distinct."""

from __future__ import annotations

import numpy as np

from hybrid_hac import seeding


def test_every_consumer_has_its_own_stream():
    ids = [getattr(seeding, n) for n in seeding.__all__ if n != "stream"]
    assert len(set(ids)) == len(ids) == 4
    draws = [seeding.stream(7, i).random(16) for i in ids]
    draws.append(np.random.default_rng(7).random(16))  # the environment's main stream
    for i in range(len(draws)):
        for j in range(i + 1, len(draws)):
            assert not np.allclose(draws[i], draws[j])
    np.testing.assert_array_equal(seeding.stream(7, 4).random(4), seeding.stream(7, 4).random(4))
