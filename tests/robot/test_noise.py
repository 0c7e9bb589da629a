"""The front camera's prefetched pixel noise is the stream's own draws, bit for bit."""

import numpy as np
import pytest

from host.robot.noise import PrefetchedNormals, normal_float32
from host.robot.render import BeaconScene, beacon_frame


@pytest.mark.parametrize("seed", [1, 7, 2026])
def test_prefetched_blocks_are_the_generators_own_draws(seed):
    shape = (48, 64)
    direct = np.random.default_rng(seed)
    prefetched = PrefetchedNormals(np.random.default_rng(seed), shape)
    for loc, scale in [(0.0, 2.0), (0.0, 1.0), (3.5, 0.7), (-1.0, 11.0), (0.0, 2.0)]:
        want = direct.normal(loc, scale, shape)
        got = prefetched.normal(loc, scale, shape)
        assert got.dtype == want.dtype and np.array_equal(got, want)


def test_beacon_frames_are_the_same_with_the_prefetch():
    scenes = [BeaconScene(d, b) for d, b in [(40.0, 3.0), (150.0, -8.0), (400.0, 20.0), (90.0, 0.0)]]
    direct = np.random.default_rng(5)
    prefetched = PrefetchedNormals(np.random.default_rng(5), (480, 640))
    for scene in scenes:
        assert np.array_equal(beacon_frame(scene, direct), beacon_frame(scene, prefetched))


def test_a_draw_beside_the_prefetch_is_refused():
    rng = np.random.default_rng(3)
    noise = PrefetchedNormals(rng, (8, 8))
    noise.normal(0.0, 1.0, (8, 8))
    rng.uniform()  # another part of the code draws from the same stream: the order would be wrong
    with pytest.raises(RuntimeError, match="drawn from beside"):
        noise.normal(0.0, 1.0, (8, 8))


def test_only_its_own_shape():
    noise = PrefetchedNormals(np.random.default_rng(3), (8, 8))
    with pytest.raises(ValueError, match="blocks of"):
        noise.normal(0.0, 1.0, (4, 4))


def test_the_float32_noise_is_the_cast_of_the_same_draws_whatever_the_scale_asked():
    shape = (32, 40)
    direct = np.random.default_rng(11)
    prefetched = PrefetchedNormals(np.random.default_rng(11), shape)
    for loc, scale in [(0.0, 2.0), (0.0, 2.0), (0.0, 2.0), (1.0, 3.0), (0.0, 2.0)]:  # a change of scale too
        want = direct.normal(loc, scale, shape).astype(np.float32)
        got = prefetched.normal_float32(loc, scale, shape)
        assert got.dtype == np.float32 and np.array_equal(got, want)


@pytest.mark.parametrize("seed", [3, 11])
def test_normal_float32_is_the_cast_of_the_streams_draws_from_either_source(seed):
    """A Generator's and a PrefetchedNormals' float32 noise, frame after frame, are the cast of
    `normal(loc, scale, shape)` drawn from the same stream, bit for bit."""
    reference = np.random.default_rng(seed)
    plain, prefetched = np.random.default_rng(seed), PrefetchedNormals(np.random.default_rng(seed), (48, 64))
    for loc, scale in [(0.0, 2.0), (0.0, 2.0), (1.5, 0.5), (0.0, 2.0)]:
        want = reference.normal(loc, scale, (48, 64)).astype(np.float32)
        for got in (normal_float32(plain, loc, scale, (48, 64)), normal_float32(prefetched, loc, scale, (48, 64))):
            assert got.dtype == np.float32 and np.array_equal(got.view(np.uint32), want.view(np.uint32))
