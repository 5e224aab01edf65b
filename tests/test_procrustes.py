"""Tests of helpers.procrustes: Horn's quaternion method against SVD (Kabsch) and trimesh, and bad input."""

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers.core import geometry as g
from helpers.core.procrustes import horn, horn_quaternion_matrix, kabsch, rms_residual


def random_T(rng):
    return g.make_T(g.R_from_quat(rng.normal(size=4)), rng.normal(0, 0.5, 3))


def test_hand_computed_rotation_about_z():
    P = np.array([[1.0, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0]])
    T_true = g.make_T(g.R_z(np.pi / 2), [1.0, 2.0, 3.0])
    Q = g.transform_points(T_true, P)
    # (1, 0, 0) -> (0, 1, 0) + t: check the hand-made expectation before comparing matrices.
    np.testing.assert_allclose(Q[0], [1.0, 3.0, 3.0], atol=1e-12)
    np.testing.assert_allclose(horn(P, Q), T_true, atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 100_000), st.integers(3, 30))
def test_exact_recovery_and_agreement_with_kabsch(seed, n):
    rng = np.random.default_rng(seed)
    P = rng.normal(0, 0.1, (n, 3))
    T = random_T(rng)
    Q = g.transform_points(T, P)
    s = np.linalg.svd(P - P.mean(0), compute_uv=False)
    if s[1] / s[0] < 1e-3:  # hypothesis may draw nearly collinear sets; those are tested separately
        return
    Th = horn(P, Q)
    np.testing.assert_allclose(Th, T, atol=1e-8)
    np.testing.assert_allclose(Th, kabsch(P, Q), atol=1e-8)
    assert rms_residual(Th, P, Q) < 1e-9


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 100_000))
def test_noisy_and_weighted_match_kabsch_and_trimesh(seed):
    rng = np.random.default_rng(seed)
    P = rng.normal(0, 0.1, (12, 3))
    Q = g.transform_points(random_T(rng), P) + rng.normal(0, 0.005, P.shape)
    Th = horn(P, Q)
    np.testing.assert_allclose(Th, kabsch(P, Q), atol=1e-8)
    M = trimesh.registration.procrustes(P, Q, reflection=False, translation=True, scale=False, return_cost=False)
    np.testing.assert_allclose(Th, M, atol=1e-8)
    w = rng.uniform(0.1, 2.0, 12)
    np.testing.assert_allclose(horn(P, Q, w), kabsch(P, Q, w), atol=1e-8)
    assert np.linalg.det(Th[:3, :3]) == pytest.approx(1.0)


def test_weights_ignore_an_outlier():
    rng = np.random.default_rng(0)
    P = rng.normal(0, 0.1, (8, 3))
    T = random_T(rng)
    Q = g.transform_points(T, P)
    Q[3] += [0.5, -0.3, 0.2]
    w = np.ones(8)
    w[3] = 0.0
    np.testing.assert_allclose(horn(P, Q, w), T, atol=1e-10)
    assert g.rotation_error_deg(horn(P, Q)[:3, :3], T[:3, :3]) > 1.0


def test_always_a_proper_rotation_even_for_a_mirrored_target():
    rng = np.random.default_rng(1)
    P = rng.normal(0, 0.1, (10, 3))
    Q = P * [1, 1, -1]  # a reflection: no rotation reproduces it
    for fn in (horn, kabsch):
        T = fn(P, Q)
        g.as_transform(T)  # orthonormal, det +1
        assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
    np.testing.assert_allclose(horn(P, Q), kabsch(P, Q), atol=1e-8)


def test_planar_points_are_fine():
    P = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0]], dtype=float)
    T = g.make_T(g.R_from_rpy(0.3, -0.2, 1.0), [0.1, 0.2, 0.3])
    np.testing.assert_allclose(horn(P, g.transform_points(T, P)), T, atol=1e-10)


def test_quaternion_matrix_eigenvector_is_the_rotation():
    rng = np.random.default_rng(2)
    P = rng.normal(0, 0.1, (6, 3))
    T = random_T(rng)
    Pc = P - P.mean(0)
    Qc = g.transform_points(T, P)
    Qc = Qc - Qc.mean(0)
    N = horn_quaternion_matrix(Pc.T @ Qc)
    np.testing.assert_allclose(N, N.T)
    assert np.trace(N) == pytest.approx(0.0, abs=1e-12)  # Horn's N is traceless
    ev, V = np.linalg.eigh(N)
    q = V[:, -1]
    np.testing.assert_allclose(g.R_from_quat(q), T[:3, :3], atol=1e-10)
    with pytest.raises(ValueError, match=r"S must have shape \(3, 3\)"):
        horn_quaternion_matrix(np.eye(4))


def test_bad_input():
    P = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=float)
    with pytest.raises(ValueError, match="at least 3 point pairs"):
        horn(P[:2], P[:2])
    with pytest.raises(ValueError, match="same shape"):
        horn(P, P[:2])
    line = np.array([[0, 0, 0], [1, 1, 1], [2, 2, 2], [3, 3, 3]], dtype=float)
    with pytest.raises(ValueError, match="collinear"):
        horn(line, line)
    with pytest.raises(ValueError, match="Q is .*collinear"):
        horn(np.vstack([P, [1, 1, 0]]), line)
    with pytest.raises(ValueError, match="one value per point"):
        horn(P, P, weights=[1, 1])
    with pytest.raises(ValueError, match="at least 3 points need a positive weight"):
        horn(P, P, weights=[1, 1, 0])
    with pytest.raises(ValueError, match="finite"):
        horn(P, P, weights=[1, np.nan, 1])
    with pytest.raises(ValueError, match=r"P must have shape \(N, 3\)"):
        horn(np.zeros((4, 2)), np.zeros((4, 2)))
