"""Tests for helpers.pose: PnP-RANSAC, back-projection (Eq. 1-2), spectral outlier rejection, Horn (the paper's
``pose_horn`` alone, and ``pose_horn_checked``, what the pipeline runs), ICP, CLI.

Synthetic problems are numpy/trimesh-generated with known poses: a tool-sized box (29 x 11 x 7 cm) with 20
keypoints on its faces (away from the edges, like the twin's keypoints), seen from 0.5-0.8 m, its depth image
ray-cast. Real data: the LM-O frame with depth in ../shared/data (skipped where absent).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

import helpers.pose as pose
from helpers.core import geometry as g
from helpers.core import io
from helpers.core.config import GENERATED, SHARED_DATA
from helpers.core.procrustes import horn
from helpers.pose import metrics

K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
EXTENTS = (0.29, 0.11, 0.07)
BACKGROUND_M = 1.5


def make_problem(rng, n=20, margin=0.01):
    """(box mesh, model keypoints (n, 3) m, T_cam_obj) with keypoints on the faces >= margin from an edge."""
    ext = np.asarray(EXTENTS)
    box = trimesh.creation.box(extents=ext)
    pts = []
    while len(pts) < n:
        p, _ = trimesh.sample.sample_surface(box, 200, seed=int(rng.integers(2**31)))
        d_edge = np.sort(ext / 2 - np.abs(p), axis=1)[:, 1]
        pts.extend(p[d_edge > margin])
    R = g.R_from_rpy(*rng.uniform(-np.pi, np.pi, 3))
    t = np.r_[rng.uniform(-0.05, 0.05, 2), rng.uniform(0.5, 0.8)]
    return box, np.asarray(pts[:n]), g.make_T(R, t)


def render_depth(mesh, T_cam_obj, K, shape=(480, 640)):
    """Ray-cast z-depth (H, W) metres of ``mesh`` posed by ``T_cam_obj``; background at BACKGROUND_M."""
    m = mesh.copy()
    m.apply_transform(T_cam_obj)
    H, W = shape
    pr = g.project_points(m.vertices, K)
    u0, v0 = np.maximum(np.floor(pr.min(0)).astype(int) - 2, 0)
    u1, v1 = np.minimum(np.ceil(pr.max(0)).astype(int) + 2, [W - 1, H - 1])
    vv, uu = np.mgrid[v0:v1 + 1, u0:u1 + 1]
    uv = np.c_[uu.ravel(), vv.ravel()].astype(float)
    o, d = g.pixel_rays(uv, K)
    loc, idx, _ = m.ray.intersects_location(o, d, multiple_hits=False)
    D = np.full((H, W), BACKGROUND_M, dtype=np.float32)
    D[vv.ravel()[idx], uu.ravel()[idx]] = loc[:, 2]
    return D


@pytest.fixture(scope="module")
def problems():
    rng = np.random.default_rng(7)
    out = []
    for _ in range(24):
        box, kp, T = make_problem(rng)
        out.append((box, kp, T, render_depth(box, T, K)))
    return out


def errs(res, T):
    if not res.ok:
        return np.inf, np.inf
    return metrics.translation_error(res.T_cam_obj, T), metrics.rotation_error(res.T_cam_obj, T)


def uv_of(kp, T):
    return g.project_points(g.transform_points(T, kp), K)


# --------------------------------------------------------------------------- PnP


def test_pnp_noise_free_recovers_pose_exactly(problems):
    _, kp, T, _ = problems[0]
    res = pose.pose_pnp(uv_of(kp, T), kp, K)
    assert res.ok and res.reason == ""
    t_err, r_err = errs(res, T)
    assert t_err < 1e-6 and r_err < 1e-4
    assert res.inliers.all() and res.info["rms_px"] < 1e-4


def test_result_unpacks_as_pose_and_inliers(problems):
    _, kp, T, _ = problems[0]
    T_est, inliers = pose.pose_pnp(uv_of(kp, T), kp, K)
    assert T_est.shape == (4, 4) and inliers.shape == (20,) and inliers.dtype == bool


def test_pnp_with_distortion(problems):
    _, kp, T, _ = problems[1]
    dist = np.array([-0.2, 0.05, 0.001, -0.001, 0.0])
    uv = g.project_points(g.transform_points(T, kp), K, dist)
    res = pose.pose_pnp(uv, kp, K, dist)
    assert res.ok
    t_err, r_err = errs(res, T)
    assert t_err < 1e-5 and r_err < 1e-3


@pytest.mark.parametrize("method", ["epnp", "sqpnp", "iterative"])
def test_pnp_methods_by_name(problems, method):
    _, kp, T, _ = problems[2]
    res = pose.pose_pnp(uv_of(kp, T), kp, K, method=method)
    assert res.ok and res.method == f"pnp-{method}"
    assert errs(res, T)[0] < 1e-4


def test_pnp_unknown_method_is_a_value_error(problems):
    _, kp, T, _ = problems[0]
    with pytest.raises(ValueError, match="method must be one of"):
        pose.pose_pnp(uv_of(kp, T), kp, K, method="p5p")


def test_pnp_is_reproducible_with_outliers(problems):
    _, kp, T, _ = problems[3]
    uv, _, _ = pose.perturb_keypoints(uv_of(kp, T), np.random.default_rng(0), 1.0, 0.4)
    a = pose.pose_pnp(uv, kp, K, seed=3)
    b = pose.pose_pnp(uv, kp, K, seed=3)
    assert a.ok and np.array_equal(a.T_cam_obj, b.T_cam_obj) and np.array_equal(a.inliers, b.inliers)


def test_pnp_ransac_rejects_outliers(problems):
    rng = np.random.default_rng(1)
    t_errs = []
    for _, kp, T, _ in problems[:12]:
        uv, out, _ = pose.perturb_keypoints(uv_of(kp, T), rng, 1.0, 0.3)
        res = pose.pose_pnp(uv, kp, K)
        t_errs.append(errs(res, T)[0])
        if res.ok:
            assert not np.any(res.inliers & out), "an outlier moved by >= 15 px was kept as an inlier"
    assert np.median(t_errs) < 0.005


def test_pnp_confidence_threshold_drops_keypoints(problems):
    _, kp, T, _ = problems[0]
    conf = np.linspace(0, 1, 20)
    res = pose.pose_pnp(uv_of(kp, T), kp, K, conf=conf, min_conf=0.5)
    assert res.ok and not res.inliers[conf < 0.5].any() and res.info["n_usable"] == int((conf >= 0.5).sum())


# --------------------------------------------------------------------------- back-projection (Eq. 1-2)


def test_backproject_eq_1_2_by_hand():
    depth = np.full((480, 640), 2.0, dtype=np.float32)
    uv = np.array([[320.0, 240.0], [620.0, 40.0], [20.5, 470.0]])
    pts, valid = pose.backproject_keypoints(uv, depth, K)
    assert valid.all()
    # X = Z (u - cx) / fx, Y = Z (v - cy) / fy
    expected = np.array([[0.0, 0.0, 2.0], [2 * 300 / 600, 2 * -200 / 600, 2.0], [2 * -299.5 / 600, 2 * 230 / 600, 2.0]])
    np.testing.assert_allclose(pts, expected, atol=1e-6)


def test_backproject_marks_invalid_depth_not_zero():
    depth = np.full((480, 640), 1.0, dtype=np.float32)
    depth[100:120, 100:120] = 0.0  # a hole
    depth[300:310, 300:310] = np.nan
    uv = np.array([[110.0, 110.0], [305.0, 305.0], [-5.0, 10.0], [np.nan, 3.0], [400.0, 400.0]])
    pts, valid = pose.backproject_keypoints(uv, depth, K)
    assert valid.tolist() == [False, False, False, False, True]
    assert np.isnan(pts[:4]).all() and np.isfinite(pts[4]).all()


def test_pixel_depths_read_the_nearest_pixel():
    # the paper's T_z: the depth image at the keypoint's pixel, nothing interpolated
    vv, uu = np.mgrid[0:480, 0:640]
    depth = (0.5 + 0.002 * (uu - 300)).astype(np.float64)
    depth[10, 10] = 0.0
    z = pose.pixel_depths([[300.4, 200.0], [300.6, 200.0], [10.2, 9.8], [-0.6, 5.0], [np.nan, 1.0]], depth)
    assert z[0] == depth[200, 300] and z[1] == depth[200, 301]
    assert np.isnan(z[2:]).all()  # no depth there, off the image, missing
    with pytest.raises(ValueError, match=r"\(H, W\) image"):
        pose.pixel_depths([[1.0, 1.0]], np.zeros((4, 4, 3)))


def test_keypoint_depths_window_is_robust_to_a_few_missing_pixels():
    depth = np.full((480, 640), 0.8, dtype=np.float32)
    depth[200, 200] = 0.0  # the keypoint's own pixel has no depth
    depth[201, 199] = 0.0
    z, _ = pose.keypoint_depths(np.array([[200.0, 200.0]]), depth)
    assert z[0] == pytest.approx(0.8)
    assert np.isnan(pose.pixel_depths([[200.0, 200.0]], depth)[0])  # the paper's read finds none


def test_keypoint_depths_plane_fit_is_subpixel_on_a_slanted_surface():
    # z = 0.5 + 0.002 * u (a plane slanted along u); the keypoint sits between pixel centres.
    vv, uu = np.mgrid[0:480, 0:640]
    depth = (0.5 + 0.002 * (uu - 300)).astype(np.float64)
    uv = np.array([[300.4, 200.0]])
    z, slope = pose.keypoint_depths(uv, depth)
    z_true = 0.5 + 0.002 * 0.4
    assert abs(z[0] - z_true) < 1e-6 and slope[0] == pytest.approx(0.002)
    assert abs(pose.pixel_depths(uv, depth)[0] - z_true) > 5e-4  # the nearest pixel's depth is off by the slope


def test_backproject_with_distortion_undistorts_the_pixel(problems):
    dist = np.array([-0.25, 0.08, 0.0, 0.0, 0.0])
    P = np.array([[0.1, -0.05, 0.9]])
    uv = g.project_points(P, K, dist)
    depth = np.full((480, 640), 0.9)
    pts, valid = pose.backproject_keypoints(uv, depth, K, dist)
    np.testing.assert_allclose(pts, P, atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), holes=st.floats(0.0, 0.6), edge=st.booleans())
def test_keypoint_depths_plane_matches_least_squares(seed, holes, edge):
    # one 5 x 5 window with missing pixels and a depth edge: the plane's depth and slope against np.linalg.lstsq
    rng = np.random.default_rng(seed)
    dv, du = (a.reshape(-1) for a in np.mgrid[-2:3, -2:3])
    a, b, c = rng.uniform(0.4, 1.5), rng.uniform(-0.004, 0.004), rng.uniform(-0.004, 0.004)
    patch = a + b * du + c * dv + rng.normal(0, 2e-4, du.size)
    if edge:
        patch[du > 0] += 0.05  # a step beyond the 1 cm edge tolerance: those pixels must not count
    good = rng.random(du.size) >= holes
    depth = np.where(good, patch, 0.0).reshape(5, 5)
    frac = rng.uniform(-0.5, 0.5, 2)
    z, slope = pose.keypoint_depths(np.array([2.0 + frac]), depth)
    pts, valid = pose.lift_keypoints([2.0 + frac], z, K)
    if good.mean() < 0.3:  # too few depths in the window: invalid, never zero-filled
        assert not valid[0] and np.isnan(pts[0]).all()
        return
    z_med = np.median(patch[good])
    w = good & (np.abs(patch - z_med) <= 0.01)
    A = np.column_stack([np.ones(du.size), du, dv])
    if w.sum() >= 6 and np.linalg.det(A[w].T @ A[w]) > 1e-3 * w.sum() ** 3:
        coef = np.linalg.lstsq(A[w], patch[w], rcond=None)[0]
        assert pts[0, 2] == pytest.approx(coef[0] + coef[1] * frac[0] + coef[2] * frac[1], abs=1e-9)
        assert slope[0] == pytest.approx(np.hypot(coef[1], coef[2]), abs=1e-9)
    else:  # too few or too clustered pixels for a plane: the median stays, no slope
        assert pts[0, 2] == pytest.approx(z_med, abs=1e-12) and slope[0] == 0.0


def test_keypoint_depths_window_at_the_image_border_counts_only_pixels_inside():
    depth = np.full((480, 640), 0.8)
    depth[:, :2] = 3.0  # a far wall at the left edge, inside the window of a keypoint at u = 0
    z, _ = pose.keypoint_depths(np.array([[0.2, 100.0], [639.4, 479.4], [640.6, 100.0], [1e30, 5.0]]), depth)
    assert np.isfinite(z).tolist() == [True, True, False, False]
    assert z[0] == pytest.approx(3.0)  # 10 of the 15 pixels inside are the wall's (clipped ones ignored)
    assert z[1] == pytest.approx(0.8)


# --------------------------------------------------------------------------- spectral rejection


def test_consistency_affinity_by_hand():
    model = np.array([[0.0, 0, 0], [0.1, 0, 0], [0, 0.2, 0]])
    obs = model.copy()
    obs[2] = [0.0, 0.21, 0.0]  # distances to point 2 grow by 1 cm and by about 0.9 cm
    A = pose.consistency_affinity(obs, model, sigma_m=0.01)
    assert A[0, 0] == 0 and A[0, 1] == pytest.approx(1.0)
    assert A[0, 2] == pytest.approx(np.exp(-1.0))
    d_obs, d_mod = np.hypot(0.1, 0.21), np.hypot(0.1, 0.2)
    assert A[1, 2] == pytest.approx(np.exp(-(((d_obs - d_mod) / 0.01) ** 2)))
    np.testing.assert_allclose(A, A.T)


@pytest.mark.parametrize("method", ["eigen", "sklearn"])
def test_spectral_inliers_finds_the_rigid_set(method):
    rng = np.random.default_rng(2)
    model = rng.uniform(-0.1, 0.1, (12, 3))
    T = g.make_T(g.R_from_rpy(0.3, -0.5, 1.0), [0.05, 0.0, 0.7])
    obs = g.transform_points(T, model) + rng.normal(scale=0.0005, size=(12, 3))
    bad = [2, 5, 9]
    obs[bad] += rng.normal(scale=0.05, size=(3, 3))
    obs[7] = np.nan
    mask = pose.spectral_inliers(obs, model, method=method)
    expected = np.ones(12, bool)
    expected[bad + [7]] = False
    assert mask.tolist() == expected.tolist()


def test_spectral_inliers_bad_method():
    with pytest.raises(ValueError, match="method must be"):
        pose.spectral_inliers(np.zeros((3, 3)), np.zeros((3, 3)), method="kmeans")


def test_restarted_sets_start_with_the_papers_pass():
    rng = np.random.default_rng(2)
    model = rng.uniform(-0.1, 0.1, (10, 3))
    obs = g.transform_points(g.make_T(g.R_from_rpy(0.3, -0.5, 1.0), [0.05, 0.0, 0.7]), model)
    obs[[1, 6]] += 0.04
    valid, sigma = np.ones(10, bool), np.full(10, 0.001)
    sets = pose.restarted_sets(obs, model, valid, 0.005, sigma, 3)
    assert len(sets) == 4 and np.array_equal(sets[0], pose.spectral_inliers(obs, model, valid, 0.005, sigma))
    # a pass started from a wrong point keeps that point and drops the rigid set it disagrees with
    start = int(pose.eigen_order(pose.consistency_affinity(obs, model, 0.005, sigma))[0])
    assert all(s[start] for s in sets)


# --------------------------------------------------------------------------- the paper's pose_horn alone


def pixel_centred_problem(n=12, seed=0):
    """Model keypoints (n, 3), T_cam_obj, their pixels (n, 2) at pixel centres and a depth image that holds
    each keypoint's exact depth at its pixel: Eq. 1-2 recover the camera-frame keypoints exactly."""
    rng = np.random.default_rng(seed)
    uv = np.c_[rng.integers(40, 600, n), rng.integers(40, 440, n)].astype(float)
    z = rng.uniform(0.5, 0.8, n)
    T = g.make_T(g.R_from_rpy(*rng.uniform(-np.pi, np.pi, 3)), [0.02, -0.01, 0.65])
    model = g.transform_points(g.invert_T(T), g.backproject(uv, z, K))
    depth = np.full((480, 640), 1.5)
    depth[uv[:, 1].astype(int), uv[:, 0].astype(int)] = z
    return model, T, uv, depth


def test_paper_pose_horn_exact_keypoints_and_depth_give_the_true_pose():
    model, T, uv, depth = pixel_centred_problem()
    for reject in ("eigen", "sklearn", None):
        res = pose.pose_horn(uv, depth, K, model, reject=reject)
        assert res.ok and res.method == "horn" + (f"+{reject}" if reject else "")
        # two clusters are asked of SpectralClustering, so it keeps the larger part of an all-inlier set
        assert res.inliers.all() or reject == "sklearn"
        t_err, r_err = errs(res, T)
        # the angle comes from arccos((trace - 1) / 2): one rounding step of the trace below 3 already reads
        # sqrt(2 * 2.2e-16) rad = 1.2e-6 deg, so 1e-5 deg is exact up to the measure's own resolution
        assert t_err < 1e-9 and r_err < 1e-5 and res.info["rms_m"] < 1e-9


def test_paper_pose_horn_rejects_a_wrong_depth():
    model, T, uv, depth = pixel_centred_problem(seed=1)
    u, v = uv[4].astype(int)
    depth[v, u] -= 0.05  # something 5 cm in front of keypoint 4
    res = pose.pose_horn(uv, depth, K, model)
    assert res.ok and res.inliers.tolist() == [i != 4 for i in range(12)]
    assert errs(res, T)[0] < 1e-9
    assert errs(pose.pose_horn(uv, depth, K, model, reject=None), T)[0] > 1e-3  # kept, the point bends the fit
    # Horn weighted by the confidences: a near-zero weight on the wrong point leaves the fit all but exact
    conf = np.where(np.arange(12) == 4, 0.0, 1.0)
    assert errs(pose.pose_horn(uv, depth, K, model, conf=conf, reject=None), T)[0] < 1e-6


def test_paper_pose_horn_on_the_box_rejects_outliers(problems):
    # the paper's method alone (pixel depth, one rejection, Horn): hidden keypoints and wrong ones rejected
    rng = np.random.default_rng(3)
    e, e_none = [], []
    for _, kp, T, D in problems:
        uv, _, _ = pose.perturb_keypoints(uv_of(kp, T), rng, 1.0, 0.3)
        e.append(errs(pose.pose_horn(uv, D, K, kp), T)[0])
        e_none.append(errs(pose.pose_horn(uv, D, K, kp, reject=None), T)[0])
    assert np.median(e) < 0.005 and np.median(e) < 0.25 * np.median(e_none), (np.median(e), np.median(e_none))


# --------------------------------------------------------------------------- the targets


def test_target_gt_keypoints_1px_both_methods_under_5mm_and_1deg(problems):
    """Target: with GT keypoints + 1 px noise, PnP and Horn both < 5 mm and < 1 degree (median)."""
    rng = np.random.default_rng(3)
    e = {"pnp": [], "horn": []}
    for _, kp, T, D in problems:
        uv = uv_of(kp, T) + rng.normal(scale=1.0, size=(20, 2))
        e["pnp"].append(errs(pose.pose_pnp(uv, kp, K), T))
        e["horn"].append(errs(pose.pose_horn_checked(uv, D, K, kp), T))
    for name, v in e.items():
        med_t, med_r = np.median(np.array(v), axis=0)
        assert med_t < 0.005, f"{name}: median translation error {med_t * 1000:.2f} mm"
        assert med_r < 1.0, f"{name}: median rotation error {med_r:.2f} deg"


def test_spectral_rejection_beats_horn_without_rejection_under_outliers(problems):
    rng = np.random.default_rng(4)
    for frac in (0.2, 0.4):
        with_rej, without = [], []
        for _, kp, T, D in problems:
            uv, _, _ = pose.perturb_keypoints(uv_of(kp, T), rng, 1.0, frac)
            with_rej.append(errs(pose.pose_horn_checked(uv, D, K, kp, reject="eigen"), T))
            without.append(errs(pose.pose_horn_checked(uv, D, K, kp, reject=None), T))
        w, wo = np.median(np.array(with_rej), axis=0), np.median(np.array(without), axis=0)
        assert w[0] < 0.01 and w[0] < 0.25 * wo[0], f"{frac:.0%} outliers: {w[0]:.4f} m vs {wo[0]:.4f} m"
        assert w[1] < 0.25 * wo[1], f"{frac:.0%} outliers: {w[1]:.2f} deg vs {wo[1]:.2f} deg"


def test_sklearn_spectral_clustering_also_rejects(problems):
    rng = np.random.default_rng(5)
    t = []
    for _, kp, T, D in problems[:8]:
        uv, _, _ = pose.perturb_keypoints(uv_of(kp, T), rng, 1.0, 0.3)
        t.append(errs(pose.pose_horn_checked(uv, D, K, kp, reject="sklearn"), T)[0])
    assert np.median(t) < 0.01


def test_occluder_in_front_breaks_horn_without_rejection_only(problems):
    rng = np.random.default_rng(6)
    e_rej, e_none, e_pnp = [], [], []
    for _, kp, T, D in problems:
        uv = uv_of(kp, T) + rng.normal(scale=0.5, size=(20, 2))
        D_occ, occ = pose.add_occluder(D, uv, 0.3, rng)
        assert occ.sum() == 6 and (D_occ <= D + 1e-6).all()
        e_rej.append(errs(pose.pose_horn_checked(uv, D_occ, K, kp), T)[0])
        e_none.append(errs(pose.pose_horn_checked(uv, D_occ, K, kp, reject=None), T)[0])
        e_pnp.append(errs(pose.pose_pnp(uv, kp, K), T)[0])
    assert np.median(e_rej) < 0.01 < np.median(e_none)
    assert np.median(e_pnp) < 0.005  # PnP never looks at the depth


# --------------------------------------------------------------------------- failures are results, not exceptions


def test_bad_inputs_give_failed_results_with_reasons(problems):
    _, kp, T, D = problems[0]
    uv = uv_of(kp, T)
    few = uv.copy()
    few[3:] = np.nan
    r = pose.pose_pnp(few, kp, K)
    assert not r.ok and r.T_cam_obj is None and "fewer than 4" in r.reason and not r.inliers.any()
    for horn_solver in (pose.pose_horn, pose.pose_horn_checked):
        r = horn_solver(np.where(np.arange(20)[:, None] < 2, uv, np.nan), D, K, kp)
        assert not r.ok and "fewer than 3" in r.reason
        r = horn_solver(uv, np.zeros_like(D), K, kp)
        assert not r.ok and "all depths invalid" in r.reason
        r = horn_solver(uv, D, K, kp[:10])
        assert not r.ok and "mismatched model" in r.reason
        with pytest.raises(ValueError, match="reject must be"):
            horn_solver(uv, D, K, kp, reject="ransac")
    r = pose.pose_pnp(uv[:15], kp, K)
    assert not r.ok and "mismatched model" in r.reason
    r = pose.pose_pnp(np.full((20, 2), np.nan), kp, K)
    assert not r.ok and "NaN" in r.reason
    r = pose.estimate_pose(uv, K, kp, "horn", depth=None)
    assert not r.ok and "no depth" in r.reason


def test_collinear_inliers_fail_cleanly():
    # every model keypoint on one line: the rotation about it is undetermined
    kp = np.c_[np.linspace(-0.1, 0.1, 8), np.zeros(8), np.zeros(8)]
    T = g.make_T(g.R_from_rpy(0.2, 0.1, 0.3), [0, 0, 0.6])
    uv = uv_of(kp, T)
    D = np.full((480, 640), 0.6, dtype=np.float32)
    r1, r2, r3 = pose.pose_pnp(uv, kp, K), pose.pose_horn(uv, D, K, kp), pose.pose_horn_checked(uv, D, K, kp)
    assert not r1.ok and "collinear" in r1.reason
    assert not r2.ok and "collinear" in r2.reason
    assert not r3.ok and "collinear" in r3.reason


def test_video_loop_never_raises_on_garbage():
    rng = np.random.default_rng(8)
    kp = rng.uniform(-0.1, 0.1, (20, 3))
    for _ in range(30):
        uv = rng.uniform(-100, 800, (20, 2))
        uv[rng.random(20) < 0.3] = np.nan
        D = np.where(rng.random((480, 640)) < 0.5, rng.uniform(0.3, 2.0, (480, 640)), 0.0)
        for m in ("pnp", "horn"):
            res = pose.estimate_pose(uv, K, kp, m, D)
            assert isinstance(res, pose.PoseResult)
            assert (res.T_cam_obj is None) == (not res.ok)


# --------------------------------------------------------------------------- ICP


def test_icp_refines_a_perturbed_pose(problems):
    box, kp, T, D = problems[4]
    rng = np.random.default_rng(9)
    Dn = np.where(D < BACKGROUND_M, D + rng.normal(scale=0.001, size=D.shape), D).astype(np.float32)
    T0 = g.make_T(T[:3, :3] @ g.R_from_rpy(0.03, -0.02, 0.03), T[:3, 3] + [0.006, -0.004, 0.005])
    model_pts = pose.surface_points(box, 3000)
    scene = pose.depth_points_near(Dn, K, T0, model_pts)
    assert 200 < len(scene) <= 2000
    r = pose.refine_icp(T0, model_pts, scene)
    assert r.ok and np.isfinite(r.cost)
    before = (metrics.translation_error(T0, T), metrics.rotation_error(T0, T))
    after = (metrics.translation_error(r.T_cam_obj, T), metrics.rotation_error(r.T_cam_obj, T))
    assert after[0] < 0.5 * before[0] and after[1] < 0.5 * before[1], (before, after)


def test_icp_without_scene_points_reports_failure(problems):
    box, _, T, _ = problems[0]
    r = pose.refine_icp(T, pose.surface_points(box, 500), np.zeros((3, 3)))
    assert not r.ok and "scene points" in r.reason and np.array_equal(r.T_cam_obj, T)


# --------------------------------------------------------------------------- real data (LM-O)


LMO = SHARED_DATA / "lmo_scene2_dev"


def test_real_lmo_depth_horn_with_rejection_beats_without():
    if not (LMO / "depth" / "000003.png").is_file():
        pytest.skip(f"real LM-O frame {LMO / 'depth' / '000003.png'} absent")
    scene = io.BopScene(LMO)
    D, cam = scene.depth(3), scene.cameras[3]
    t_rej, t_none = [], []
    for oid in (5, 8, 9, 12):  # the well-visible objects of frame 3
        kp = io.read_keypoints(LMO / "keypoints_lmo.json", obj_id=oid).points
        T = next(x.T_cam_obj for x in scene.gt[3] if x.obj_id == oid)
        uv = g.project_points(g.transform_points(T, kp), cam.K)
        assert errs(pose.pose_pnp(uv, kp, cam.K), T)[0] < 1e-5
        t_rej.append(errs(pose.pose_horn_checked(uv, D, cam.K, kp), T)[0])
        t_none.append(errs(pose.pose_horn_checked(uv, D, cam.K, kp, reject=None), T)[0])
    # The published poses are themselves off by a few mm, so the bar is 1 cm.
    assert np.median(t_rej) < 0.01 and np.median(t_rej) < np.median(t_none)


# --------------------------------------------------------------------------- BOP CSV and the command line


def _write_scene(root, problems, n=6, depth=True):
    """A small BOP scene of the synthetic problems: scene_camera, scene_gt, scene_kpts, depth."""
    cams, gt, kpts = {}, {}, {}
    box, kp = problems[0][0], problems[0][1]
    for i, (_, _, T, _) in enumerate(problems[:n]):
        fid = 3 * i  # ids are not contiguous
        cams[fid] = io.Camera(K=K)
        gt[fid] = [io.GTInstance(1, T)]
        uv = uv_of(kp, T)
        kpts[fid] = [{"obj_id": 1, "keypoints": np.c_[uv, np.ones(20)]}]
        if depth:
            io.write_depth(root / "depth" / f"{fid:06d}.png", render_depth(box, T, K))
    io.write_scene_camera(root / "scene_camera.json", cams)
    io.write_scene_gt(root / "scene_gt.json", gt)
    io.write_scene_kpts(root / "scene_kpts.json", kpts)
    io.write_keypoints(root / "kp.json", io.Keypoints(kp, [f"kp{i:02d}" for i in range(20)]))
    mesh_mm = box.copy()
    mesh_mm.apply_scale(1000.0)
    mesh_mm.export(root / "box.ply")
    return sorted(cams)


def test_write_bop_results_round_trip(tmp_path, problems):
    rows = [{"scene_id": 2, "im_id": 5, "obj_id": 1, "score": 0.9, "T_cam_obj": problems[0][2], "time": 0.01}]
    path = pose.write_bop_results(tmp_path / "r.csv", rows)
    assert path.read_text().splitlines()[0] == "scene_id,im_id,obj_id,score,R,t,time"
    back = metrics.read_bop_results(path)
    assert back[0]["im_id"] == 5 and np.allclose(back[0]["T_cam_obj"], problems[0][2], atol=1e-6)
    with pytest.raises(FileExistsError):
        pose.write_bop_results(tmp_path / "r.csv", rows)


def test_cli_estimate_and_evaluate_on_a_synthetic_scene(tmp_path, problems, capsys):
    root = tmp_path / "scene"
    fids = _write_scene(root, problems)
    out = tmp_path / "res.csv"
    rc = pose.main([str(root), "--gt-keypoints-noise", "1", "--keypoints", str(root / "kp.json"),
                    "--method", "both", "--out", str(out), "--icp", "--mesh", str(root / "box.ply")])
    assert rc == 0
    text = capsys.readouterr().out
    assert "pnp:" in text and "horn:" in text
    for m in ("pnp", "horn"):
        rows = metrics.read_bop_results(tmp_path / f"res_{m}.csv")
        assert {r["im_id"] for r in rows} <= set(fids) and len(rows) >= len(fids) - 1
        assert pose.main_evaluate([str(tmp_path / f"res_{m}.csv"), str(root), "--mesh", str(root / "box.ply")]) == 0
        table = capsys.readouterr().out
        assert "Table I" in table and "Table II" in table and "ADD" in table


def test_cli_keypoints_from_predictions_with_confidence(tmp_path, problems):
    root = tmp_path / "scene"
    fids = _write_scene(root, problems, n=3, depth=False)
    preds = {fid: [{"obj_id": 1, "keypoints": r[0]["keypoints"], "confidence": [0.9] * 20}]
             for fid, r in io.read_scene_kpts(root / "scene_kpts.json").items()}
    io.write_scene_kpts(tmp_path / "pred.json", preds)
    out = tmp_path / "p.csv"
    assert pose.main([str(root), "--keypoints-from", str(tmp_path / "pred.json"), "--keypoints",
                      str(root / "kp.json"), "--out", str(out), "--min-conf", "0.5"]) == 0
    assert len(metrics.read_bop_results(out)) == len(fids)
    with pytest.raises(FileExistsError):
        pose.main([str(root), "--keypoints-from", str(tmp_path / "pred.json"), "--keypoints",
                   str(root / "kp.json"), "--out", str(out)])


def test_cli_on_data_samples_val_bg1(tmp_path):
    scene_dir = GENERATED / "val_bg1"
    kp = GENERATED.parent.parent / "models" / "obj_000001_keypoints.json"
    if not (GENERATED / ".complete").is_file() or not kp.is_file():
        pytest.skip(f"rendered samples {GENERATED / '.complete'} or {kp} absent (make samples)")
    out = tmp_path / "bg1.csv"
    # the workbook's command line (python -m helpers estimate): --keypoints defaults to the samples' model
    from helpers import pipeline

    assert pipeline.estimate([str(scene_dir), "--gt-keypoints-noise", "1", "--method", "both", "--out", str(out)]) == 0
    for m in ("pnp", "horn"):
        rows = metrics.read_bop_results(tmp_path / f"bg1_{m}.csv")
        s = metrics.summarize(metrics.evaluate_scene(rows, io.BopScene(scene_dir)))
        assert s["n_failed"] <= 0.1 * s["n_frames"] and s["median_t"] < 0.01, (m, s)


def test_twin_gt_keypoints_1px_both_methods_under_5mm_and_1deg(tmp_path):
    """The issue's 1 px target on the rendered validation videos (the twin's depth: noise, edges, hidden keypoints)."""
    kp = GENERATED.parent.parent / "models" / "obj_000001_keypoints.json"
    if not (GENERATED / ".complete").is_file() or not kp.is_file():
        pytest.skip(f"rendered samples {GENERATED / '.complete'} or {kp} absent (make samples)")
    for name in ("val_bg1", "val_bg2"):
        out = tmp_path / f"{name}.csv"
        args = [str(GENERATED / name), "--gt-keypoints-noise", "1", "--keypoints", str(kp), "--method", "both",
                "--out", str(out)]
        assert pose.main(args) == 0
        scene = io.BopScene(GENERATED / name)
        for m in ("pnp", "horn"):
            rows = metrics.read_bop_results(tmp_path / f"{name}_{m}.csv")
            s = metrics.summarize(metrics.evaluate_scene(rows, scene))
            print(f"{name} {m}: median {s['median_t'] * 1000:.2f} mm, {s['median_r']:.2f} deg")
            assert s["n_failed"] == 0 and s["median_t"] < 0.005 and s["median_r"] < 1.0, (name, m, s)


def test_refine_rgbd_recovers_the_pose_from_a_perturbed_start(problems):
    _, kp, T, _ = problems[0]
    X = g.transform_points(T, kp)
    T0 = g.make_T(g.R_from_rpy(0.03, -0.02, 0.04), [0.004, -0.003, 0.006]) @ T
    T_r = pose.refine_rgbd(T0, kp, X[:, :2] / X[:, 2:], X[:, 2], 1 / 600, 0.002)
    t_err, r_err = errs(pose.PoseResult(T_r, np.ones(20, bool), True), T)
    assert t_err < 1e-9 and r_err < 1e-7


def test_refine_rgbd_uses_pixels_where_depth_is_noisy(problems):
    """Depth noise of 5 mm along the ray, 1 px across: Horn weighs both alike, the refinement does not and is the
    more accurate fit."""
    rng = np.random.default_rng(12)
    e_horn, e_ref = [], []
    for _, kp, T, _ in problems:
        X = g.transform_points(T, kp)
        xy = X[:, :2] / X[:, 2:] + rng.normal(0, 1 / 600, (20, 2))
        z = X[:, 2] + rng.normal(0, 0.005, 20)
        T_h = horn(kp, np.c_[xy * z[:, None], z])
        T_r = pose.refine_rgbd(T_h, kp, xy, z, 1 / 600, 0.005)
        e_horn.append(metrics.rotation_error(T_h, T))
        e_ref.append(metrics.rotation_error(T_r, T))
    # measured here: medians 0.48 vs 0.60 deg (the pixels pin the rotation about the line of sight)
    assert np.median(e_ref) < 0.85 * np.median(e_horn) and np.mean(e_ref) < np.mean(e_horn), \
        (np.median(e_ref), np.median(e_horn))


def test_refine_rgbd_pixels_alone_where_depth_is_missing(problems):
    _, kp, T, _ = problems[1]
    X = g.transform_points(T, kp)
    z = X[:, 2].copy()
    z[::2] = np.nan  # half the keypoints hidden: their pixel counts, their depth does not
    z[1] += 0.05  # ... and would pull the fit if it did
    T0 = g.make_T(g.R_from_rpy(0.01, 0.0, -0.01), [0.002, 0.0, 0.0]) @ T
    T_r = pose.refine_rgbd(T0, kp, X[:, :2] / X[:, 2:], z, 1 / 600, np.where(np.arange(20) == 1, np.inf, 0.002))
    assert errs(pose.PoseResult(T_r, np.ones(20, bool), True), T)[1] < 1e-4


def test_keypoint_rows_accepts_predict_scene_layout():
    kp = np.c_[np.arange(20.0), np.arange(20.0), np.linspace(0, 1, 20)]
    rows = pose.keypoint_rows({"7": {"bbox": [0, 0, 5, 5], "score": 0.9, "keypoints": kp, "obj_id": 1}})
    assert list(rows) == [7] and rows[7][0]["obj_id"] == 1
    np.testing.assert_allclose(rows[7][0]["confidence"], kp[:, 2])


def test_controlled_trials_same_input_for_every_solver(problems):
    box, kp, T, D = problems[0]
    frames = [{"uv": uv_of(kp, T), "depth": D, "K": K, "dist": None, "T_gt": T}]
    out = pose.controlled_trials(frames, kp, np.random.default_rng(0), 4, noise_px=0.5, occluder_fraction=0.2,
                                 icp=True, model_points=pose.surface_points(box, 1000))
    assert set(out) == {"pnp", "horn", "horn+spectral", "pnp+icp", "horn+icp", "horn+spectral+icp", "T_gt"}
    assert all(len(v) == 4 for v in out.values())
    assert errs(pose.PoseResult(out["pnp"][0], np.ones(20, bool), True), out["T_gt"][0])[0] < 0.005


def test_cli_horn_without_depth_folder_is_a_clear_error(tmp_path, problems):
    root = tmp_path / "scene"
    _write_scene(root, problems, n=2, depth=False)
    for method in ("horn", "both"):
        with pytest.raises(ValueError, match=r"scene .*scene has no depth/ folder.*use --method pnp"):
            pose.main([str(root), "--gt-keypoints-noise", "1", "--keypoints", str(root / "kp.json"), "--method",
                       method, "--out", str(tmp_path / "h.csv")])
    assert not (tmp_path / "h.csv").exists()


def test_cli_model_files_are_required_without_a_models_folder(tmp_path, problems, capsys):
    # the stage knows no workbook paths: the caller's models folder (python -m helpers passes the samples') or flags
    root = tmp_path / "scene"
    _write_scene(root, problems, n=2)
    base = [str(root), "--gt-keypoints-noise", "1", "--out", str(tmp_path / "r.csv")]
    with pytest.raises(SystemExit):
        pose.main(base)
    assert "--keypoints is required" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        pose.main([*base, "--keypoints", str(root / "kp.json"), "--icp"])
    assert "--mesh is required" in capsys.readouterr().err
    models = tmp_path / "models"
    models.mkdir()
    (models / "obj_000001_keypoints.json").write_bytes((root / "kp.json").read_bytes())
    assert pose.main(base, models=models) == 0 and (tmp_path / "r.csv").is_file()


def test_cli_has_no_checkpoint_option(tmp_path, problems):
    # the pose stage reads keypoint files; running the networks is the networks stage's (python -m helpers predict)
    with pytest.raises(SystemExit):
        pose.main([str(tmp_path), "--checkpoint", str(tmp_path / "ckpt"), "--out", str(tmp_path / "x.csv")])


def test_horn_reports_failure_rather_than_a_pose_that_contradicts_the_image(problems):
    # The depth shows a wall 15 cm in front of the object: the lifted points lie on a plane, and a pose fitted
    # to them mostly fails to reproject the 2D keypoints, which the check turns into a failure with its reason.
    # (Not always: a pose slid along the viewing rays can still reproject many keypoints within 10 px.)
    reasons = []
    for _, kp, T, _ in problems[:8]:
        wall = np.full((480, 640), T[2, 3] - 0.15, dtype=np.float32)
        res = pose.pose_horn_checked(uv_of(kp, T), wall, K, kp)
        reasons.append(res.reason)
        assert res.ok == (res.reason == "")
    assert sum("disagrees with the 2D keypoints" in r for r in reasons) >= 5, reasons
    res = pose.pose_horn_checked(uv_of(kp, T), wall, K, kp, verify_px=None)
    assert res.ok  # without the check the wrong pose would have been returned


# --------------------------------------------------------------------------- color: the turn about the long axis

YELLOW, BLACK, GREY = (230, 190, 20), (25, 25, 25), (140, 140, 140)


def colored_cylinder(pattern: str = "panel"):
    """A 2 x 14 cm cylinder along z: yellow with a black 70-degree panel ("panel", the turn is visible) or
    with black bands along z only ("bands", every turn looks the same); grey end caps."""
    m = trimesh.creation.cylinder(radius=0.02, height=0.14, sections=96)
    c = m.triangles_center
    side = np.abs(m.face_normals[:, 2]) < 0.5
    if pattern == "panel":
        az = np.degrees(np.arctan2(c[:, 1], c[:, 0]))
        dark = side & (az > 0) & (az < 70)
    else:
        dark = side & (np.floor((c[:, 2] + 0.07) / 0.02) % 2 == 0)
    rgb = np.where(dark[:, None], BLACK, YELLOW)
    rgb[~side] = GREY
    m.visual.face_colors = np.c_[rgb, np.full(len(rgb), 255)].astype(np.uint8)
    return m


def render_rgbd(mesh, T_cam_obj, shape=(480, 640)):
    """Ray-cast RGB (Lambert-shaded face colors on a mid-grey background) and z-depth of ``mesh``."""
    m = mesh.copy()
    m.apply_transform(T_cam_obj)
    H, W = shape
    vv, uu = np.mgrid[0:H, 0:W]
    uv = np.c_[uu.ravel(), vv.ravel()].astype(float)
    o, d = g.pixel_rays(uv, K)
    loc, idx, tri = m.ray.intersects_location(o, d, multiple_hits=False)
    img = np.full((H * W, 3), 110.0)
    shade = 0.35 + 0.65 * np.clip(-(m.face_normals[tri] @ np.array([0.3, -0.5, 0.81])), 0, None)
    img[idx] = m.visual.face_colors[tri, :3] * shade[:, None]
    D = np.full(H * W, BACKGROUND_M, dtype=np.float32)
    D[idx] = loc[:, 2]
    return img.reshape(H, W, 3).astype(np.uint8), D.reshape(H, W)


def panel_facing_pose(tilt: float = 0.3):
    """T_cam_obj of the cylinder lying across the image, its panel (azimuth 35 deg) turned to the camera."""
    a = np.deg2rad(35.0)
    panel = np.array([np.cos(a), np.sin(a), 0.0])
    E = np.c_[panel, [0.0, 0.0, 1.0], np.cross(panel, [0.0, 0.0, 1.0])]
    f1 = np.array([0.0, tilt, -1.0]) / np.hypot(tilt, 1.0)
    F = np.c_[f1, [1.0, 0.0, 0.0], np.cross(f1, [1.0, 0.0, 0.0])]
    return g.make_T(F @ E.T, [0.01, -0.02, 0.5])


def turned(T, surface, deg):
    return pose.axis_turns(T, surface, np.deg2rad([deg]))[0]


@pytest.fixture(scope="module")
def cylinder_view():
    mesh = colored_cylinder("panel")
    T = panel_facing_pose()
    img, D = render_rgbd(mesh, T)
    return mesh, pose.colored_surface(mesh, 3000), T, img, D


@pytest.mark.parametrize("start_deg", [-30.0, -12.0, 25.0, 40.0])
def test_color_refinement_finds_the_turn_about_the_long_axis(cylinder_view, start_deg):
    mesh, surf, T, img, D = cylinder_view
    assert abs(abs(surf.axis[2]) - 1) < 1e-3  # the cylinder's long axis is z
    r = pose.refine_roll_color(turned(T, surf, start_deg), surf, img, K, D)
    assert r.ok, r.reason
    assert abs(r.angle_deg + start_deg) <= 3.0, r.angle_deg  # one 1.5-degree step either side, and the prior
    assert metrics.rotation_error(r.T_cam_obj, T) < 3.0
    assert r.score > r.score_before


def test_color_refinement_keeps_the_pose_when_colors_cannot_tell_the_turns_apart():
    mesh = colored_cylinder("bands")
    T = panel_facing_pose()
    img, D = render_rgbd(mesh, T)
    surf = pose.colored_surface(mesh, 3000)
    r = pose.refine_roll_color(turned(T, surf, 20.0), surf, img, K, D)
    assert r.ok and abs(r.angle_deg) <= 1.5, r.angle_deg  # the prior keeps the input on a flat score


def test_color_refinement_without_depth_uses_facing_points_only(cylinder_view):
    mesh, surf, T, img, D = cylinder_view
    r = pose.refine_roll_color(turned(T, surf, 25.0), surf, img, K, depth=None)
    assert r.ok and abs(r.angle_deg + 25.0) <= 3.0, r.angle_deg


def test_color_refinement_bad_inputs(cylinder_view):
    mesh, surf, T, img, D = cylinder_view
    grey = pose.refine_roll_color(T, surf, img[..., 0], K, D)
    assert not grey.ok and "(H, W, 3)" in grey.reason and np.allclose(grey.T_cam_obj, T)
    away = T.copy()
    away[:3, 3] = [3.0, 0.0, 0.5]  # projects outside the image
    r = pose.refine_roll_color(away, surf, img, K, D)
    assert not r.ok and "model points seen" in r.reason and np.allclose(r.T_cam_obj, away)
    with pytest.raises(ValueError, match="step_deg"):
        pose.refine_roll_color(T, surf, img, K, D, step_deg=0)
    with pytest.raises(ValueError, match="no vertex, face or texture colors"):
        pose.colored_surface(trimesh.creation.box())
    one = trimesh.creation.box()
    one.visual.face_colors = [200, 10, 10, 255]
    with pytest.raises(ValueError, match="one color only"):
        pose.colored_surface(one)


@settings(max_examples=40, deadline=None)
@given(a=st.floats(-3.0, 3.0), b=st.floats(-3.0, 3.0), s=st.floats(-0.07, 0.07))
def test_axis_turns_fix_the_axis_and_compose(a, b, s):
    surf = pose.ColoredSurface(np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), np.array([0.01, -0.02, 0.03]),
                                np.array([0.0, 0.6, 0.8]))
    T = g.make_T(g.R_from_rpy(0.3, -0.2, 1.0), [0.1, 0.0, 0.6])
    Tab = pose.axis_turns(T, surf, np.array([a, b, a + b, 0.0]))
    on_axis = surf.centroid + s * surf.axis
    assert np.allclose(g.transform_points(Tab[0], on_axis[None]), g.transform_points(T, on_axis[None]), atol=1e-9)
    assert np.allclose(pose.axis_turns(Tab[0], surf, np.array([b]))[0], Tab[2], atol=1e-9)
    assert np.allclose(Tab[3], T)


def test_estimate_pose_with_color_then_icp_on_the_cylinder(cylinder_view):
    mesh, surf, T, img, D = cylinder_view
    kp = pose.surface_points(mesh, 20, seed=3)
    start = turned(T, surf, 30.0)  # keypoints consistent with a pose turned 30 deg: the long-axis ambiguity
    uv = uv_of(kp, start)
    res = pose.estimate_pose(uv, K, kp, "pnp", depth=D, icp=True, model_points=pose.surface_points(mesh, 2000),
                             color=surf, image=img)
    assert res.ok and res.method.endswith("+icp+color"), res.method
    assert res.info["color"]["ok"] and abs(res.info["color"]["angle_deg"] + 30) <= 4.5
    assert metrics.rotation_error(res.T_cam_obj, T) < 3.0 and "icp_after_color" in res.info
    with pytest.raises(ValueError, match="needs the image"):
        pose.estimate_pose(uv, K, kp, "pnp", color=surf)


def test_color_refinement_on_the_twin_lowers_the_yaw_error(tmp_path):
    """Shipped networks, quick validation frames: HORN+ICP then the color turn (+ICP) against HORN+ICP alone.

    Measured with the shipped networks: mean |yaw| 3.67 -> 2.93 deg (BG1), 1.40 -> 0.92 deg (BG2); on the full
    videos 3.47 -> 1.34 and 1.68 -> 1.03 (README). (With the networks trained on 230 deg arcs, whose keypoints left
    larger turns, it halved them: 4.4 -> 1.15 and 6.8 -> 2.43 deg.)"""
    kp = GENERATED.parent.parent / "models" / "obj_000001_keypoints.json"
    ck = GENERATED.parent.parent / "checkpoints"
    if not (GENERATED / ".complete").is_file() or not (ck / "hourglass.pt").is_file():
        pytest.skip(f"rendered samples {GENERATED / '.complete'} or shipped checkpoints {ck} absent")
    pipeline = pytest.importorskip("helpers.pipeline")
    for name in ("val_bg1", "val_bg2"):
        yaw = {}
        for extra in ([], ["--color"]):
            out = tmp_path / f"{name}{len(extra)}.csv"
            # the networks' predictions, then the pose stage: the command line's glue (python -m helpers estimate)
            assert pipeline.estimate([str(GENERATED / name), "--checkpoint", str(ck), "--method", "horn", "--icp",
                                      *extra, "--out", str(out)]) == 0
            errors = metrics.evaluate_scene(metrics.read_bop_results(out), io.BopScene(GENERATED / name))
            yaw[bool(extra)] = np.mean([abs(e.yaw) for e in errors])
        print(f"{name}: mean |yaw| {yaw[False]:.2f} -> {yaw[True]:.2f} deg with the color turn")
        assert yaw[True] < yaw[False], yaw
    bad = tmp_path / "grey.ply"
    trimesh.creation.box(extents=(0.1, 0.1, 0.1)).export(bad)
    with pytest.raises(ValueError, match="grey.ply: the mesh has no"):
        pose.main([str(GENERATED / "val_bg1"), "--gt-keypoints-noise", "1", "--keypoints", str(kp), "--color",
                   "--mesh", str(bad), "--out", str(tmp_path / "x.csv")])


def _facing(kp, T):
    """For keypoints on the box's faces: True where the face a keypoint lies on faces the camera (convex: visible)."""
    ext = np.asarray(EXTENTS) / 2
    axis = np.argmin(ext - np.abs(kp), axis=1)  # the face a keypoint lies on
    normal = np.zeros_like(kp)
    normal[np.arange(len(kp)), axis] = np.sign(kp[np.arange(len(kp)), axis])
    centre = -T[:3, :3].T @ T[:3, 3]
    return np.einsum("ij,ij->i", normal, centre - kp) > 0


def test_self_occlusion_on_a_convex_box_is_facing_away(problems):
    """On a convex mesh a surface point is hidden exactly when its face turns away from the camera."""
    for box, kp, T, _ in problems[:12]:
        hidden = pose.self_occluded(T, kp, pose.as_ray_caster(box))
        np.testing.assert_array_equal(hidden, ~_facing(kp, T))
    with pytest.raises(ValueError, match="mesh must be a trimesh.Trimesh or a RayCaster; got str"):
        pose.as_ray_caster("box.ply")


def test_pnp_on_the_visible_keypoints_undoes_a_shrink_of_the_hidden_ones(problems):
    """The networks' error on the twin: hidden keypoints drawn 5 % towards the object's centre, visible ones exact.
    Plain PnP turns the shrink into depth; the refinement on the keypoints the first pose leaves unhidden does
    not. Where the box shows one face only (its keypoints in one plane) the first pose is kept."""
    plain_t, visible_t, n_planar = [], [], 0
    for box, kp, T, _ in problems:
        uv = uv_of(kp, T)
        hidden = ~_facing(kp, T)
        centre = uv_of(np.zeros((1, 3)), T)[0]
        uv[hidden] = centre + 0.95 * (uv[hidden] - centre)
        plain = pose.pose_pnp(uv, kp, K, reprojection_error_px=8.0)
        res = pose.pose_pnp_visible(uv, kp, K, pose.as_ray_caster(box), reprojection_error_px=8.0)
        assert res.ok and res.info["n_hidden"] == hidden.sum()
        if pose.coplanar(kp[~hidden]):
            n_planar += 1
            assert not res.info["visible_pass"] and res.method == "pnp-epnp"
            continue
        assert res.info["visible_pass"] and res.method == "pnp-epnp-visible" and not res.inliers[hidden].any()
        plain_t.append(errs(plain, T)[0])
        visible_t.append(errs(res, T)[0])
    assert len(visible_t) >= 12 and n_planar >= 1
    assert max(visible_t) < 1e-6 and np.median(plain_t) > 2e-3, (max(visible_t), np.median(plain_t))


def test_the_huber_refinement_recovers_the_pose_and_pulls_less_towards_an_outlier(problems):
    """From a pose 2 deg and 1 cm off, exact keypoints give the pose back; with one keypoint 40 px off, the Huber
    fit stays nearer the truth than OpenCV's plain least squares (cv2.solvePnPRefineLM) from the same start."""
    rng = np.random.default_rng(3)
    huber_t, plain_t = [], []
    for _, kp, T, _ in problems[:10]:
        start = T @ g.make_T(g.R_from_rpy(*np.deg2rad(rng.normal(0, 2, 3))), rng.normal(0, 0.01, 3))
        uv = uv_of(kp, T)
        assert np.abs(pose.refine_pose_huber(start, uv, kp, K) - T).max() < 1e-7
        bad = uv.copy()
        bad[0] += (40.0, -30.0)
        huber_t.append(np.linalg.norm(pose.refine_pose_huber(start, bad, kp, K)[:3, 3] - T[:3, 3]))
        rvec, tvec = g.rvec_tvec_from_T(start)
        r, t = cv2.solvePnPRefineLM(kp, bad, K, np.zeros(5), rvec.reshape(3, 1).copy(), tvec.reshape(3, 1).copy())
        plain_t.append(np.linalg.norm(t.ravel() - T[:3, 3]))
    assert np.median(huber_t) < 0.5 * np.median(plain_t), (np.median(huber_t), np.median(plain_t))
    with pytest.raises(ValueError, match="huber_px must be > 0; got 0"):
        pose.refine_pose_huber(T, uv, kp, K, huber_px=0)


def test_pnp_on_the_visible_keypoints_keeps_the_first_pose_when_too_few_are_seen(problems):
    box, kp, T, _ = next(p for p in problems if not pose.coplanar(p[1][_facing(p[1], p[2])]))
    uv, caster = uv_of(kp, T), pose.as_ray_caster(box)
    n_seen = int(_facing(kp, T).sum())
    res = pose.pose_pnp_visible(uv, kp, K, caster, min_visible=n_seen + 1)
    assert res.ok and not res.info["visible_pass"] and res.method == "pnp-epnp"
    assert pose.pose_pnp_visible(uv, kp, K, caster, min_visible=n_seen).info["visible_pass"]
    with pytest.raises(ValueError, match="min_visible must be >= 4 .*; got 3"):
        pose.pose_pnp_visible(uv, kp, K, caster, min_visible=3)
    assert pose.coplanar(np.c_[np.random.default_rng(0).normal(size=(9, 2)), np.zeros(9)])
    assert not pose.coplanar(kp) and pose.coplanar(kp[:3])


def test_horn_on_the_visible_keypoints_drops_the_hidden_ones_that_read_the_near_surface(problems):
    """Exact keypoints, rendered depth: a hidden keypoint's pixel reads the near face, so it back-projects a box
    thickness too near. The second Horn pass never keeps such a keypoint, and where the first one did, it is nearer
    the truth; with too few unhidden keypoints the first pose stays."""
    improved, kept_first = 0, 0
    for box, kp, T, depth in problems:
        uv, hidden = uv_of(kp, T), ~_facing(kp, T)
        plain = pose.pose_horn_checked(uv, depth, K, kp)
        res = pose.pose_horn_visible(uv, depth, K, kp, pose.as_ray_caster(box))
        # hidden as the first pose sees it
        assert res.ok and res.info["n_hidden"] == pose.self_occluded(plain.T_cam_obj, kp, pose.as_ray_caster(box)).sum()
        if not res.info["visible_pass"]:
            kept_first += 1
            assert res.method == plain.method and np.allclose(res.T_cam_obj, plain.T_cam_obj)
            continue
        assert res.method == "horn+eigen-visible" and not res.inliers[hidden].any()
        assert errs(res, T)[0] < 1.5e-3, errs(res, T)
        if plain.inliers[hidden].any() and errs(res, T)[0] < errs(plain, T)[0] - 4e-4:
            improved += 1
    assert improved >= 3 and kept_first >= 1, (improved, kept_first)
    box, kp, T, depth = problems[0]
    with pytest.raises(ValueError, match=r"min_visible must be >= 3 \(Horn needs three points\); got 2"):
        pose.pose_horn_visible(uv_of(kp, T), depth, K, kp, pose.as_ray_caster(box), min_visible=2)
    via = pose.estimate_pose(uv_of(kp, T), K, kp, "horn", depth=depth, visible=pose.as_ray_caster(box))
    assert via.method == "horn+eigen-visible"


def test_cli_estimate_visible_only(tmp_path, problems, capsys):
    root = tmp_path / "scene"
    fids = _write_scene(root, problems, depth=False)
    box_ply = root / "box.ply"  # the scene's box, in mm as model files are
    out = tmp_path / "v.csv"
    assert pose.main([str(root), "--gt-keypoints-noise", "1", "--keypoints", str(root / "kp.json"), "--visible-only",
                      "--mesh", str(box_ply), "--out", str(out)]) == 0
    rows = metrics.read_bop_results(out)
    assert {r["im_id"] for r in rows} == set(fids)
    s = metrics.summarize(metrics.evaluate_scene(rows, io.BopScene(root)))
    assert s["median_t"] < 0.01, s
    # Horn too, on a scene with depth
    root_d = tmp_path / "scene_depth"
    _write_scene(root_d, problems, depth=True)
    out_h = tmp_path / "h.csv"
    assert pose.main([str(root_d), "--gt-keypoints-noise", "1", "--keypoints", str(root_d / "kp.json"),
                      "--visible-only", "--method", "horn", "--mesh", str(root_d / "box.ply"),
                      "--out", str(out_h)]) == 0
    s = metrics.summarize(metrics.evaluate_scene(metrics.read_bop_results(out_h), io.BopScene(root_d)))
    assert s["median_t"] < 0.01, s
    with pytest.raises(ValueError, match="has no depth/ folder"):
        pose.main([str(root), "--gt-keypoints-noise", "1", "--keypoints", str(root / "kp.json"), "--visible-only",
                   "--method", "horn", "--mesh", str(box_ply), "--out", str(tmp_path / "h2.csv")])
    assert not (tmp_path / "h2.csv").exists()
