"""Tests of helpers.core.raycast: hand-computed hits on a unit cube and a plane, both backends, misses, empty input."""

import numpy as np
import pytest
import trimesh

from helpers.core.raycast import RayCaster

BACKENDS = ["trimesh"] + (["embree"] if RayCaster(trimesh.creation.box()).backend == "embree" else [])


def plane(z=1.0, half=1.0):
    """Two triangles spanning the square |x|, |y| <= half at height z, as a (2, 3, 3) array."""
    a, b, c, d = [-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]
    return np.array([[a, b, c], [a, c, d]])


@pytest.mark.parametrize("backend", BACKENDS)
def test_unit_cube_hand_computed_distances(backend):
    cube = trimesh.creation.box(extents=(1.0, 1.0, 1.0))  # faces at +-0.5
    rc = RayCaster(cube, backend=backend)
    assert rc.backend == backend
    origins = np.array([[0.0, 0.0, 3.0], [2.0, 0.1, 0.2], [0.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    dirs = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    t, geom, tri = rc.cast(origins, dirs)
    assert np.allclose(t[:3], [2.5, 1.5, 0.5], atol=1e-6)  # from outside, from outside, from the centre
    assert t[3] == np.inf and geom[3] == -1 and tri[3] == -1  # passes beside the cube
    assert geom[:3].tolist() == [0, 0, 0]
    # the triangle reported is one that contains the hit point
    hit = origins[0] + t[0] * dirs[0]
    assert np.allclose(cube.triangles[tri[0]][:, 2], 0.5) and np.allclose(hit, [0, 0, 0.5], atol=1e-6)
    assert np.allclose(rc.first_hit(origins, dirs), t)
    assert rc.occluded(origins, dirs).tolist() == [True, True, True, False]


@pytest.mark.parametrize("backend", BACKENDS)
def test_two_geometries_report_the_nearer_one(backend):
    rc = RayCaster([plane(1.0), plane(2.0, half=3.0)], backend=backend)
    o = np.zeros(3)  # one origin for all rays
    d = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8], [0.0, 0.0, -1.0]])
    t, geom, tri = rc.cast(o, d)
    # straight up: plane 0 at 1 m; tilted 36.87 deg: leaves plane 0's square (x = 0.75 at z = 1 is inside;
    # distance 1/0.8 = 1.25); down: nothing.
    assert np.allclose(t[:2], [1.0, 1.25], atol=1e-6) and geom[:2].tolist() == [0, 0]
    assert t[2] == np.inf and geom[2] == -1
    t2, geom2, _ = rc.cast(o, [[0.8, 0.0, 0.6]])  # x = 1.33 at z = 1 misses plane 0; plane 1 at 2/0.6 m
    assert np.allclose(t2, [2.0 / 0.6], atol=1e-6) and geom2.tolist() == [1]
    assert tri[0] in (0, 1)


def test_backends_agree_on_random_rays():
    if len(BACKENDS) < 2:
        pytest.skip("embreex is not installed: only the trimesh backend to compare")
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    rng = np.random.default_rng(0)
    o = rng.uniform(-1, 1, (300, 3))
    o *= 0.8 / np.linalg.norm(o, axis=1, keepdims=True)  # outside the sphere
    d = rng.uniform(-0.4, 0.4, (300, 3)) - o  # towards points around the sphere: about half hit it
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    ta, ga, _ = RayCaster(mesh, "embree").cast(o, d)
    tb, gb, _ = RayCaster(mesh, "trimesh").cast(o, d)
    assert (ga == gb).mean() > 0.99  # grazing rays may differ between the two
    both = np.isfinite(ta) & np.isfinite(tb)
    assert 100 < both.sum() < 290 and np.allclose(ta[both], tb[both], atol=1e-5)
    assert np.array_equal(RayCaster(mesh, "embree").occluded(o, d), np.isfinite(ta))


@pytest.mark.parametrize("backend", BACKENDS)
def test_empty_inputs(backend):
    rc = RayCaster(plane(), backend=backend)
    t, geom, tri = rc.cast(np.zeros((0, 3)), np.zeros((0, 3)))
    assert t.shape == geom.shape == tri.shape == (0,)
    assert rc.occluded(np.zeros((0, 3)), np.zeros((0, 3))).shape == (0,)
    empty = RayCaster([np.zeros((0, 3, 3))], backend=backend)
    t, geom, _ = empty.cast(np.zeros(3), [[0.0, 0.0, 1.0]])
    assert t.tolist() == [np.inf] and geom.tolist() == [-1]
    assert empty.occluded(np.zeros(3), [[0.0, 0.0, 1.0]]).tolist() == [False]


def test_bad_input():
    with pytest.raises(ValueError, match="backend must be"):
        RayCaster(plane(), backend="optix")
    with pytest.raises(ValueError, match=r"\(T, 3, 3\) triangle array"):
        RayCaster([np.zeros((4, 3))])
