import numpy as np
import pytest

from labelgen.errors import ShapeError
from labelgen.eval.matching import distance_matrix, mutual_nn


def test_mutual_nn_keeps_only_mutual_pairs():
    desc0 = np.array([[0.0, 0], [1, 0], [5, 5]], np.float32)
    desc1 = np.array([[0.1, 0], [0.9, 0], [5, 4.9]], np.float32)
    np.testing.assert_array_equal(mutual_nn(desc0, desc1), [[0, 0], [1, 1], [2, 2]])
    desc1 = np.array([[0.1, 0], [0.3, 0], [5, 4.9]], np.float32)
    # desc0[1] -> desc1[1] (0.49 < 0.81), but desc1[1] -> desc0[0] (0.09 < 0.49): not mutual
    np.testing.assert_array_equal(mutual_nn(desc0, desc1), [[0, 0], [2, 2]])
    assert mutual_nn(desc0[:0], desc1).shape == (0, 2)


def test_binary_descriptors_use_hamming_distance():
    rng = np.random.default_rng(0)
    desc0 = rng.integers(0, 256, (5, 32), dtype=np.uint8)
    desc1 = rng.integers(0, 256, (7, 32), dtype=np.uint8)
    expected = np.unpackbits(desc0[:, None] ^ desc1[None], axis=2).sum(axis=2)
    np.testing.assert_array_equal(distance_matrix(desc0, desc1), expected)
    noisy = desc0.copy()
    noisy[:, 0] ^= 1  # one flipped bit each: still each other's nearest neighbours
    np.testing.assert_array_equal(mutual_nn(desc0, noisy), np.stack([np.arange(5)] * 2, axis=1))


def test_float_distances_are_squared_l2():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(4, 8)).astype(np.float32), rng.normal(size=(3, 8)).astype(np.float32)
    np.testing.assert_allclose(distance_matrix(a, b), ((a[:, None] - b[None]) ** 2).sum(-1), rtol=1e-5)


def test_mismatched_descriptors_are_shape_errors():
    with pytest.raises(ShapeError, match="same D"):
        distance_matrix(np.zeros((2, 4)), np.zeros((2, 5)))
    with pytest.raises(ShapeError, match="binary against float"):
        distance_matrix(np.zeros((2, 4), np.uint8), np.zeros((2, 4), np.float32))


def test_the_ratio_matcher_drops_ambiguous_mutual_pairs():
    from labelgen.errors import ConfigError
    from labelgen.eval.matching import Matcher

    desc0 = np.array([[0.0, 0], [5, 5]], np.float32)
    desc1 = np.array([[0.1, 0], [5, 5.1], [5, 5.3]], np.float32)
    # row 1: nearest 0.1, second 0.3 -> ratio 0.33; row 0: nearest 0.1, second ~7.0
    np.testing.assert_array_equal(Matcher("mnn")(desc0, desc1), [[0, 0], [1, 1]])
    np.testing.assert_array_equal(Matcher("ratio:0.3")(desc0, desc1), [[0, 0]])
    np.testing.assert_array_equal(Matcher("ratio:0.5")(desc0, desc1), [[0, 0], [1, 1]])
    assert Matcher("ratio:0.8")(desc0, desc1[:1]).tolist() == [[0, 0]]  # one candidate: no second to compare
    for bad in ("ratio:0", "ratio:1.5", "ratio:x", "knn"):
        with pytest.raises(ConfigError):
            Matcher(bad)
