"""The instruments' noise generator: xoshiro256** and SplitMix64 against their published
vectors, the polar method's normals, determinism per seed."""

from __future__ import annotations

import numpy as np
import pytest

from modelgen.model.noise import NoiseStream, seed_state, splitmix64


def test_xoshiro256starstar_reproduces_the_reference_outputs_from_state_1_2_3_4():
    # the outputs of Blackman and Vigna's xoshiro256starstar.c from the state {1, 2, 3, 4}
    # (the vector the rand_xoshiro crate's tests use)
    rng = NoiseStream(state=[1, 2, 3, 4])
    expected = [11520, 0, 1509978240, 1215971899390074240, 1216172134540287360,
                607988272756665600, 16172922978634559625, 8476171486693032832,
                10595114339597558777, 2904607092377533576]  # fmt: skip
    assert [rng.next_u64() for _ in expected] == expected


def test_splitmix64_reproduces_its_reference_outputs_and_seeds_the_state():
    x, got = 1234567, []
    for _ in range(5):
        x, z = splitmix64(x)
        got.append(z)
    assert got == [6457827717110365317, 3203168211198807973, 9817491932198370423,
                   4593380528125082431, 16408922859458223821]  # fmt: skip
    assert seed_state(1234567) == got[:4]
    assert seed_state(0)[:3] == [0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4, 0x06C45D188009454F]


def test_uniforms_carry_53_bits_in_the_unit_interval():
    rng, ref = NoiseStream(5), NoiseStream(5)
    for _ in range(100):
        u = rng.uniform()
        assert 0.0 <= u < 1.0 and u == (ref.next_u64() >> 11) / 2.0**53


def test_normals_have_unit_spread_and_are_reproducible_per_seed():
    a, b, c = NoiseStream(6), NoiseStream(6), NoiseStream(7)
    za = a.normal(0.0, 1.0, 20000)
    assert np.array_equal(za, b.normal(0.0, 1.0, 20000))
    assert not np.array_equal(za[:10], c.normal(0.0, 1.0, 10))
    assert abs(np.mean(za)) < 0.03 and np.std(za) == pytest.approx(1.0, rel=0.03)
    assert np.mean(np.abs(za) > 1.96) == pytest.approx(0.05, abs=0.01)


def test_normal_scales_like_numpy_and_keeps_the_shape():
    a, b = NoiseStream(3), NoiseStream(3)
    got = a.normal(0.5, 2.0, (2, 3))
    assert got.shape == (2, 3)
    assert np.array_equal(got.reshape(-1), [0.5 + 2.0 * b.standard_normal() for _ in range(6)])


def test_an_all_zero_state_is_refused():
    with pytest.raises(ValueError, match="not all zero"):
        NoiseStream(state=[0, 0, 0, 0])
