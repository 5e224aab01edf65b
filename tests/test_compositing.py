"""Tests of helpers.compositing: exact labels (dots under the keypoints), tight boxes, determinism, flat memory,
backgrounds, the scene writer, the CLI, and bad input."""

import json
import shutil
import tracemalloc
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers import compositing as C
from helpers.core import config, io
from helpers.core.masks import hull_mask, mask_bbox

# Keypoint i is drawn as a disc of color PALETTE[i] on a grey body: after a paste, the disc's centroid must sit
# on the transformed keypoint.
PALETTE = np.array(
    [[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 0], [255, 0, 255], [0, 255, 255], [255, 128, 0], [128, 0, 255]],
    float,
)
BODY = np.array([90.0, 90.0, 90.0])
DOT_RADIUS = 5.0
K_CAM = np.array([[300.0, 0, 160], [0, 300.0, 120], [0, 0, 1]])


def _discs(shape, centers, radius, body_mask, bg):
    """Image with anti-aliased discs (4x4 supersampling) at sub-pixel ``centers`` on a grey body."""
    H, W = shape
    img = np.empty((H, W, 3))
    img[...] = bg
    img[body_mask] = BODY
    off = (np.arange(4) + 0.5) / 4 - 0.5
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    for c, col in zip(centers, PALETTE, strict=True):
        frac = np.zeros((H, W))
        for dy in off:
            for dx in off:
                frac += (xx + dx - c[0]) ** 2 + (yy + dy - c[1]) ** 2 <= radius**2
        frac /= 16
        img = img * (1 - frac[..., None]) + frac[..., None] * col
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def make_dotted_scene(root, n=3, W=320, H=240, seed=0, empty_frames=(), hull_files=False) -> Path:
    """A labelled BOP scene (written with helpers.core.io) of an elliptic object with 8 keypoint dots per frame.

    Frame ids are 0, 2, 4, ... (not contiguous). The last keypoint is labelled invisible at the source.
    """
    rng = np.random.default_rng(seed)
    root = Path(root)
    cams, kpts, info = {}, {}, {}
    for f in range(n):
        fid = 2 * f
        body = np.zeros((H, W), np.uint8)
        c = np.array([W / 2 + rng.uniform(-20, 20), H / 2 + rng.uniform(-15, 15)])
        axes = (int(rng.uniform(62, 80)), int(rng.uniform(40, 50)))
        cv2.ellipse(body, (int(c[0]), int(c[1])), axes, float(rng.uniform(0, 180)), 0, 360, 255, -1)
        inner = cv2.erode(body, np.ones((2 * int(DOT_RADIUS) + 9,) * 2, np.uint8))
        pts = []
        while len(pts) < len(PALETTE):
            p = c + rng.uniform(-70, 70, 2)
            if inner[int(round(p[1])), int(round(p[0]))] and all(np.hypot(*(p - q)) > 4 * DOT_RADIUS for q in pts):
                pts.append(p)
        pts = np.array(pts)
        img = _discs((H, W), pts, DOT_RADIUS, body > 0, rng.uniform(150, 220, 3))
        if fid in empty_frames:
            body[:] = 0
        io.write_image(root / "rgb" / f"{fid:06d}.png", img)
        io.write_image(root / "mask" / f"{fid:06d}_000000.png", body)
        io.write_image(root / "mask_visib" / f"{fid:06d}_000000.png", body)
        if hull_files:
            io.write_image(root / "mask_hull" / f"{fid:06d}_000000.png", body)
        cams[fid] = io.Camera(K=K_CAM)
        vis = np.ones(len(pts))
        vis[-1] = 0
        kpts[fid] = [{"obj_id": 1, "keypoints": np.c_[pts, vis]}]
        b = mask_bbox(body)
        info[fid] = [{"bbox_obj": b, "bbox_visib": b, "visib_fract": 1.0}]
    io.write_scene_camera(root / "scene_camera.json", cams)
    io.write_scene_kpts(root / "scene_kpts.json", kpts)
    io.write_scene_gt_info(root / "scene_gt_info.json", info)
    return root


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return make_dotted_scene(tmp_path_factory.mktemp("dotted") / "scene", n=4)


@pytest.fixture(scope="module")
def cutouts(scene):
    return C.cutouts_from_scenes([scene])


def flat_background(color=(30, 30, 30), size=(256, 256)):
    img = np.empty((size[1], size[0], 3), np.uint8)
    img[...] = color
    while True:
        yield "flat", img


def plain_config(**kw):
    """The paper's randomization without color change: only geometry, so dot colors stay known."""
    none = C.ColorJitter(0.0, (1, 1), (1, 1), (1, 1))
    base = dict(size=(256, 256), size_range=(0.5, 0.9), obj_jitter=none, bg_jitter=none)
    base.update(kw)
    return C.DRConfig(**base)


def dot_centroid(img, mask, center, color, radius):
    """Centroid of the pixels of ``img`` that blend the body color with ``color`` near ``center``."""
    H, W = mask.shape
    r = int(np.ceil(radius)) + 3
    u0, v0 = int(round(center[0])), int(round(center[1]))
    ys, xs = np.mgrid[max(0, v0 - r):min(H, v0 + r + 1), max(0, u0 - r):min(W, u0 + r + 1)]
    pix = img[ys, xs].astype(float) - BODY
    d = color - BODY
    t = np.clip(pix @ d / (d @ d), 0, 1)
    resid = np.linalg.norm(pix - t[..., None] * d, axis=-1)
    w = np.where((resid < 25) & mask[ys, xs], t, 0.0)
    if w.sum() < 1:
        return None
    return np.array([(w * xs).sum() / w.sum(), (w * ys).sum() / w.sum()])


# --------------------------------------------------------------------------- geometry by hand


def test_paste_affine_hand_computed():
    A = C.paste_affine(90.0, 2.0, (10.0, 20.0), (100.0, 50.0))
    # +90 deg turns the image counter-clockwise as displayed: +u goes up (-v)
    assert np.allclose(C.transform_keypoints(np.array([[10.0, 20.0], [11.0, 20.0], [10.0, 21.0]]), A),
                       [[100, 50], [100, 48], [102, 50]])
    # the same convention as OpenCV's rotation matrix when the centre stays put
    assert np.allclose(C.paste_affine(33.0, 0.7, (5, 7), (5, 7)), cv2.getRotationMatrix2D((5, 7), 33.0, 0.7))
    F = C.paste_affine(0.0, 1.0, (10, 0), (10, 0), flip=True)
    assert np.allclose(C.transform_keypoints(np.array([[12.0, 3.0, 1.0]]), F), [[8.0, 3.0, 1.0]])
    with pytest.raises(ValueError, match="scale"):
        C.paste_affine(0, 0.0, (0, 0), (0, 0))
    with pytest.raises(ValueError, match="2x3"):
        C.transform_keypoints(np.zeros((2, 2)), np.eye(3))


@settings(max_examples=60, deadline=None)
@given(angle=st.floats(-360, 360), scale=st.floats(0.05, 20), cx=st.floats(-1e3, 1e3), cy=st.floats(-1e3, 1e3),
       tx=st.floats(-1e3, 1e3), ty=st.floats(-1e3, 1e3), flip=st.booleans())
def test_paste_affine_is_a_similarity(angle, scale, cx, cy, tx, ty, flip):
    A = C.paste_affine(angle, scale, (cx, cy), (tx, ty), flip=flip)
    uv = np.array([[cx, cy], [cx + 3.0, cy - 1.0], [cx - 2.0, cy + 5.0]])
    q = C.transform_keypoints(uv, A)
    assert np.allclose(q[0], (tx, ty), atol=1e-6 * (1 + abs(tx) + abs(ty) + scale * (abs(cx) + abs(cy))))
    d_in, d_out = np.linalg.norm(uv[1:] - uv[0], axis=1), np.linalg.norm(q[1:] - q[0], axis=1)
    assert np.allclose(d_out, scale * d_in, rtol=1e-9)
    assert np.isclose(np.linalg.det(A[:, :2]), (-1 if flip else 1) * scale**2, rtol=1e-9)
    # OpenCV applies the same matrix to points
    assert np.allclose(cv2.transform(uv.reshape(-1, 1, 2), A).reshape(-1, 2), q, atol=1e-6 * (1 + np.abs(q).max()))


def test_color_matrix_identity_hue_and_saturation():
    rgb = np.array([[[200, 40, 10]]], np.uint8)
    assert np.array_equal(C.apply_color(rgb, C.color_matrix()), rgb)
    M = C.color_matrix(hue_deg=120.0)  # a third of a turn about the grey axis: R -> G -> B
    assert np.allclose(M[:, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    grey = C.apply_color(rgb, C.color_matrix(saturation=0.0))[0, 0]
    assert np.ptp(grey.astype(int)) == 0 and abs(int(grey[0]) - round(0.299 * 200 + 0.587 * 40 + 0.114 * 10)) <= 1
    with pytest.raises(ValueError, match="uint8"):
        C.apply_color(np.zeros((2, 2, 3)), M)


def test_silhouette_hull():
    L = np.zeros((20, 20), bool)
    L[2:18, 2:6] = True
    L[14:18, 2:18] = True
    H = C.silhouette_hull(L)
    assert (H >= L).all() and H[10, 10] and not H[3, 16]
    assert mask_bbox(H) == mask_bbox(L) == [2, 2, 16, 16]
    assert 0 < C.hull_background_fraction(H, L) < 0.6
    # it holds the hull of the silhouette's pixels as core.masks draws it, rim pixels included
    ys, xs = np.nonzero(L)
    assert (H >= hull_mask(np.c_[xs, ys], (20, 20))).all()
    assert not C.silhouette_hull(np.zeros((5, 5))).any()
    with pytest.raises(ValueError, match=r"mask must be \(H, W\)"):
        C.silhouette_hull(np.zeros((5, 5, 3)))
    with pytest.raises(ValueError, match="empty"):
        C.hull_background_fraction(np.zeros((3, 3)), L)


# --------------------------------------------------------------------------- exact labels


@pytest.mark.parametrize("flip", [False, True])
def test_keypoints_land_on_their_dots(cutouts, flip):
    kw = {"flip_perm": tuple(range(len(PALETTE))), "p_flip": 1.0} if flip else {}
    comp = C.Compositor(cutouts, flat_background(), plain_config(**kw), seed=5)
    errs = []
    for i in range(12):
        c = comp(i)
        assert c.record["flip"] == flip
        s = c.record["scale"]
        mask = c.mask_visib
        for j, (u, v, vis) in enumerate(c.keypoints):
            r = DOT_RADIUS * s
            if not (r + 3 < u < 255 - r - 3 and r + 3 < v < 255 - r - 3):
                continue
            got = dot_centroid(c.rgb, mask, (u, v), PALETTE[j], r)
            assert got is not None, f"composite {i}: no dot {j} near its keypoint"
            errs.append(np.hypot(*(got - (u, v))))
            assert vis == (0 if j == len(PALETTE) - 1 else 1)  # source visibility kept
    errs = np.array(errs)
    assert len(errs) > 60
    assert errs.max() < 0.5, f"max keypoint-to-dot error {errs.max():.3f} px"


def test_the_papers_paste_is_hard_and_hides_nothing(cutouts):
    """The paper's compositor changes no pixel outside the pasted mask and leaves every pasted pixel visible."""
    comp = C.Compositor(cutouts, flat_background(), plain_config(), seed=1)
    for i in range(6):
        c = comp(i)
        assert (c.rgb[~c.mask] == 30).all()
        assert np.array_equal(c.mask, c.mask_visib) and c.mask.any()


def test_cv_warp_and_keypoints_share_the_matrix(cutouts):
    """The affine in the record maps source-frame pixels: warping the whole source frame puts dots there too."""
    comp = C.Compositor(cutouts, flat_background(), plain_config(), seed=2)
    c = comp(0)
    co = cutouts[c.record["cutout"]]
    A = np.asarray(c.record["affine"])
    assert np.allclose(A, c.affine)
    kp_src = co.keypoints[:, :2]
    assert np.allclose(C.transform_keypoints(kp_src, A), c.keypoints[:, :2])


def test_boxes_masks_and_visibility_agree(tmp_path, cutouts):
    cfg = C.EffectsConfig(size=(200, 160), p_occluder=1.0, max_occluders=2, min_visible=0.3)
    comp = C.EffectsCompositor(cutouts, C.procedural_backgrounds((200, 160), seed=1), cfg, seed=4)
    stats = C.write_composite_scene(tmp_path / "dr", comp, 16)
    assert stats["composites"] == 16
    sc = io.BopScene(tmp_path / "dr")
    assert sc.frame_ids == list(range(16))
    n_occ_kp = 0
    for fid in sc.frame_ids:
        full, visib = sc.mask(fid), sc.mask(fid, visible=True)
        info = sc.gt_info[fid][0]
        assert info["bbox_visib"] == mask_bbox(visib), f"frame {fid}: bbox_visib not tight to the mask"
        x, y, w, h = info["bbox_obj"]
        fx, fy, fw, fh = mask_bbox(full)
        assert x <= fx and y <= fy and x + w >= fx + fw and y + h >= fy + fh
        assert info["px_count_visib"] == visib.sum() and info["px_count_all"] == full.sum()
        assert (visib <= full).all()
        kp = sc.kpts[fid][0]["keypoints"]
        for u, v, vis in kp[:-1]:  # the last one is invisible at the source
            ui, vi = int(round(u)), int(round(v))
            if not (0 <= ui < 200 and 0 <= vi < 160):
                assert vis == 0
                continue
            assert vis == (1 if visib[vi, ui] else 0), f"frame {fid}: visibility disagrees with the mask"
            assert full[vi, ui]
            n_occ_kp += vis == 0
        assert kp[-1, 2] == 0
    assert n_occ_kp > 0, "occluders never hid a keypoint: the test saw no occlusion"
    rec = json.loads((tmp_path / "dr" / "composites.json").read_text())
    assert rec["n"] == 16 and len(rec["frames"]) == 16 and rec["stats"]["composites"] == 16
    assert np.asarray(rec["frames"]["3"]["affine"]).shape == (2, 3)
    cam = json.loads((tmp_path / "dr" / "scene_camera.json").read_text())["0"]
    assert cam["composite"] is True and "cam_R_w2c" not in cam and np.allclose(cam["cam_K"], K_CAM.ravel())


# --------------------------------------------------------------------------- determinism and memory


def test_deterministic_for_a_seed_and_independent_of_n(tmp_path, cutouts):
    def run(seed, n):
        comp = C.EffectsCompositor(cutouts, C.procedural_backgrounds((128, 96), seed=seed),
                                   C.EffectsConfig(size=(128, 96)), seed=seed)
        return [comp(i) for i in range(n)]

    a, b, d = run(3, 6), run(3, 9), run(4, 6)
    for x, y in zip(a, b[:6], strict=True):
        assert np.array_equal(x.rgb, y.rgb) and np.array_equal(x.keypoints, y.keypoints)
        assert x.record == y.record
    assert not all(np.array_equal(x.rgb, y.rgb) for x, y in zip(a, d, strict=True))


def test_memory_flat_in_n(tmp_path, cutouts):
    def traced(n):
        out = tmp_path / f"m{n}"
        # a fixed background, so the figures measure the writer (labels, images) and not which photo was largest
        comp = C.EffectsCompositor(cutouts, flat_background(size=(64, 64)), C.EffectsConfig(size=(64, 64)), seed=0)
        tracemalloc.start()
        C.write_composite_scene(out, comp, n)
        cur, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        shutil.rmtree(out)
        return cur, peak

    # the peak is a max over per-image transients (it rises a little while larger pastes turn up), so compare N
    # with 4 N once both have seen many; what is kept after a run must not grow with N at all
    (cur1, peak1), (cur4, peak4) = traced(40), traced(160)
    assert peak4 < peak1 + 64 * 1024, f"peak traced memory grew from {peak1} to {peak4} bytes"
    assert cur4 < cur1 + 32 * 1024, f"memory kept after the run grew from {cur1} to {cur4} bytes"


# --------------------------------------------------------------------------- cut-outs and bad input


def test_cutouts_hull_sources_and_crop(tmp_path, scene):
    co = C.load_silhouette_cutout(scene, 2)
    assert co.source["hull_from"] == "mask" and co.alpha.dtype == np.uint8
    sc = io.BopScene(scene)
    full = sc.mask(2)
    x0, y0 = co.origin.astype(int)
    h, w = co.alpha.shape
    assert np.array_equal(co.rgb, sc.rgb(2)[y0:y0 + h, x0:x0 + w])
    assert np.array_equal(co.alpha > 0, C.silhouette_hull(full)[y0:y0 + h, x0:x0 + w])
    ex = C.load_silhouette_cutout(scene, 2, mask="visib")
    assert np.array_equal(ex.alpha > 0, full[y0:y0 + h, x0:x0 + w])
    hs = make_dotted_scene(tmp_path / "h", n=1, hull_files=True)
    paper, full = C.load_cutout(hs, 0), C.load_silhouette_cutout(hs, 0)
    assert paper.source["hull_from"] == full.source["hull_from"] == "mask_hull"
    assert np.array_equal(paper.alpha, full.alpha) and np.array_equal(paper.rgb, full.rgb)
    assert paper.visib is None and full.visib is not None  # the paper's cut reads no silhouette
    with pytest.raises(FileNotFoundError, match="no mask_hull"):  # the paper's hull needs mask_hull/ or vertices
        C.load_cutout(scene, 2)
    with pytest.raises(ValueError, match="'hull' or 'visib'"):
        C.load_silhouette_cutout(scene, 2, mask="box")


def test_cutout_from_projected_vertices(tmp_path):
    root = make_dotted_scene(tmp_path / "v", n=1)
    for sub in ("mask", "mask_visib"):
        shutil.rmtree(root / sub)
    T = np.eye(4)
    T[:3, 3] = (0.0, 0.0, 1.0)
    io.write_scene_gt(root / "scene_gt.json", {0: [io.GTInstance(1, T)]})
    V = np.array([[-0.1, -0.05, 0], [0.1, -0.05, 0], [0.1, 0.05, 0], [-0.1, 0.05, 0], [0, 0, 0.02]])
    co = C.load_cutout(root, 0, vertices=V)
    assert co.source["hull_from"] == "vertices"
    # the box of the projected rectangle: u in 160 +- 30, v in 120 +- 15
    x, y, w, h = mask_bbox(co.alpha)
    assert (x + co.origin[0], y + co.origin[1], w, h) == (130, 105, 61, 31)
    with pytest.raises(FileNotFoundError, match="no mask_hull"):
        C.load_cutout(root, 0)


def test_empty_and_missing_masks_are_counted_or_raise(tmp_path):
    root = make_dotted_scene(tmp_path / "e", n=4, empty_frames=(2,))
    (root / "mask" / "000004_000000.png").unlink()
    (root / "mask_visib" / "000004_000000.png").unlink()
    with pytest.raises(ValueError, match="frame 2 has an empty"):
        C.load_silhouette_cutout(root, 2)
    with pytest.raises(FileNotFoundError, match="frame 4"):
        C.load_silhouette_cutout(root, 4)
    st = Counter()
    cos = C.cutouts_from_scenes([root], stats=st)
    assert len(cos) == 2 and st["empty_mask"] == 1 and st["missing_mask"] == 1
    bad = make_dotted_scene(tmp_path / "b", n=2, empty_frames=(0, 2))
    with pytest.raises(ValueError, match="no usable cut-out"):
        C.cutouts_from_scenes([bad])
    (bad / "scene_kpts.json").unlink()
    with pytest.raises(ValueError, match="not a labelled scene"):
        C.cutouts_from_scenes([bad])


def test_background_folder_bad_input(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        next(C.folder_backgrounds(tmp_path / "nope", (64, 64)))
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("no photos")
    with pytest.raises(ValueError, match="holds no images"):
        next(C.folder_backgrounds(tmp_path / "empty", (64, 64)))
    d = tmp_path / "mixed"
    d.mkdir()
    io.write_image(d / "a.png", np.full((50, 40, 3), 200, np.uint8))  # smaller than the output: upscaled
    io.write_image(d / "b.png", np.full((300, 400, 3), 10, np.uint8))
    io.write_image(d / "tiny.png", np.full((10, 10, 3), 10, np.uint8))
    (d / "broken.jpg").write_bytes(b"not a jpeg")
    (d / "zero.png").write_bytes(b"")
    st = Counter()
    got = [next(it) for it in [C.folder_backgrounds(d, (128, 96), seed=1, stats=st)] for _ in range(6)]
    assert {n for n, _ in got} == {"a.png", "b.png"}
    assert st["backgrounds_unreadable"] == 2 and st["backgrounds_small"] == 1 and st["backgrounds_upscaled"] >= 1
    for _, img in got:
        assert img.shape[0] >= 96 and img.shape[1] >= 128 and img.dtype == np.uint8
    a = [img for n, img in got if n == "a.png"][0]
    assert abs(a.shape[1] / a.shape[0] - 40 / 50) < 0.05  # never stretched
    only_bad = tmp_path / "bad"
    only_bad.mkdir()
    (only_bad / "x.png").write_bytes(b"garbage")
    with pytest.raises(ValueError, match="no readable background"):
        next(C.folder_backgrounds(only_bad, (64, 64)))


def test_cutout_larger_than_canvas_is_scaled_to_fit(cutouts):
    st = Counter()
    cfg = plain_config(size=(64, 48), scale_mode="source", scale_range=(3.0, 3.0), max_outside=0.0)
    comp = C.Compositor(cutouts, flat_background(size=(64, 48)), cfg, seed=0, stats=st)
    for i in range(5):
        c = comp(i)
        assert c.record["scale_clamped"]
        x, y, w, h = mask_bbox(c.mask)
        assert w <= 64 and h <= 48 and c.rgb.shape == (48, 64, 3)
    assert st["scale_clamped"] == 5


def test_config_and_compositor_bad_input(cutouts):
    with pytest.raises(ValueError, match="scale_mode"):
        C.DRConfig(scale_mode="huge")
    with pytest.raises(ValueError, match="size"):
        C.DRConfig(size=(8, 8))
    with pytest.raises(ValueError, match="flip_perm"):
        C.Compositor(cutouts, flat_background(), C.DRConfig(flip_perm=(0, 1)))
    with pytest.raises(ValueError, match="empty"):
        C.Compositor([], flat_background())
    with pytest.raises(ValueError, match="EffectsConfig"):
        C.EffectsCompositor(cutouts, flat_background(), C.DRConfig())
    comp = C.EffectsCompositor(cutouts, flat_background(), C.EffectsConfig(size=(256, 256)))
    comp(3)
    with pytest.raises(ValueError, match="in order"):
        comp(1)
    one = C.Compositor(cutouts, [("one", np.zeros((300, 300, 3), np.uint8))], plain_config())
    one(0)
    with pytest.raises(ValueError, match="stream ended"):
        one(1)


def test_skimage_and_procedural_backgrounds():
    st = Counter()
    it = C.skimage_backgrounds((128, 128), seed=0, stats=st)
    names = {next(it)[0] for _ in range(len(C.SKIMAGE_PHOTOS))}
    assert len(names) >= 8 and st.get("backgrounds_unreadable", 0) == 0
    p1 = [img for _, (_, img) in zip(range(2), C.procedural_backgrounds((64, 48), seed=2), strict=False)]
    p2 = [img for _, (_, img) in zip(range(2), C.procedural_backgrounds((64, 48), seed=2), strict=False)]
    assert all(np.array_equal(a, b) for a, b in zip(p1, p2, strict=True))
    assert p1[0].shape[0] >= 48 and p1[0].std() > 5


def test_existing_output_is_not_overwritten(tmp_path, cutouts):
    out = tmp_path / "o"

    def comp():
        return C.Compositor(cutouts, flat_background(size=(64, 64)), plain_config(size=(64, 64)))

    C.write_composite_scene(out, comp(), 2)
    with pytest.raises(FileExistsError, match="overwrite"):
        C.write_composite_scene(out, comp(), 2)
    with pytest.raises(ValueError, match="n must be >= 1"):
        C.write_composite_scene(tmp_path / "none", comp(), 0)
    C.write_composite_scene(out, comp(), 3, overwrite=True)
    assert io.BopScene(out).frame_ids == [0, 1, 2]
    assert not list(out.glob(".*.tmp"))


def test_a_cutout_without_camera_matrix_is_refused_before_writing(tmp_path, cutouts):
    out = tmp_path / "k"

    def comp(cos):
        return C.Compositor(cos, flat_background(size=(64, 64)), plain_config(size=(64, 64)))

    C.write_composite_scene(out, comp(cutouts), 2)
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    no_k = [cutouts[0], C.CutOut(**{**vars(cutouts[1]), "K": None})]
    with pytest.raises(ValueError, match=r"cut-out 1 \(.*frame.*\) has no camera matrix K"):
        C.write_composite_scene(out, comp(no_k), 3, overwrite=True)
    after = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before  # the scene already there is untouched
    with pytest.raises(ValueError, match="no camera matrix"):
        C.write_composite_scene(tmp_path / "fresh", comp(no_k), 1)
    assert not (tmp_path / "fresh").exists()


# --------------------------------------------------------------------------- CLI


def test_cli(tmp_path, scene, capsys):
    out = tmp_path / "cli"
    args = [str(scene), "--backgrounds", "procedural", "--n", "5", "--seed", "7", "--out", str(out),
            "--size", "128", "96"]
    assert C.main(args) == 0
    assert "wrote 5 composites" in capsys.readouterr().out
    sc = io.BopScene(out)
    assert sc.frame_ids == [0, 1, 2, 3, 4] and sc.rgb(0).shape == (96, 128, 3)
    with pytest.raises(FileExistsError, match="overwrite"):  # exists: refused
        C.main(args)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        C.main([str(scene), "--backgrounds", str(tmp_path / "none"), "--n", "2", "--out", str(tmp_path / "x")])
    with pytest.raises(ValueError, match="--n must be >= 1"):
        C.main([str(scene), "--backgrounds", "procedural", "--n", "0", "--out", str(tmp_path / "y")])


# --------------------------------------------------------------------------- the twin's scenes


def test_twin_scene_composites(tmp_path):
    src = config.GENERATED / "train_a"
    if not (config.GENERATED / ".complete").is_file() or not src.is_dir():
        pytest.skip(f"twin samples {config.GENERATED} absent (run `python -m helpers samples`)")
    st = Counter()
    cos = C.cutouts_from_scenes([src], max_cutouts=6, stats=st)
    assert len(cos) >= 4 and all(c.source["hull_from"] in ("mask_hull", "mask") for c in cos)
    hull_cost = [C.hull_background_fraction(c.alpha, c.visib) for c in cos]
    assert all(0 <= f < 0.9 for f in hull_cost)
    C.write_composite_scene(tmp_path / "tw", C.EffectsCompositor(cos, C.skimage_backgrounds((320, 240)),
                                                                 C.EffectsConfig(size=(320, 240))), 6)
    sc = io.BopScene(tmp_path / "tw")
    for fid in sc.frame_ids:
        kp = sc.kpts[fid][0]["keypoints"]
        full = sc.mask(fid)
        vis = kp[kp[:, 2] > 0]
        assert len(kp) == 20
        inside = full[np.round(vis[:, 1]).astype(int), np.round(vis[:, 0]).astype(int)]
        assert inside.all(), f"frame {fid}: a visible keypoint lies off the pasted object"


# --------------------------------------------------------------------------- the exercise grader


def test_exercise_grader(capsys):
    from helpers.exercises import check_paste_keypoints

    def mine(uv, angle_deg, scale, c_src, c_dst):
        th = np.deg2rad(angle_deg)
        R = scale * np.array([[np.cos(th), np.sin(th)], [-np.sin(th), np.cos(th)]])
        return (np.asarray(uv) - c_src) @ R.T + c_dst

    assert check_paste_keypoints(mine) is True
    assert "correct" in capsys.readouterr().out

    def clockwise(uv, angle_deg, scale, c_src, c_dst):
        return mine(uv, -angle_deg, scale, c_src, c_dst)

    assert check_paste_keypoints(clockwise) is False
    assert check_paste_keypoints(lambda *a: None) is False
    assert "not attempted" in capsys.readouterr().out


def test_affine_label_error_agrees_with_cv_warp():
    rng = np.random.default_rng(0)
    uv = rng.uniform(40, 160, (8, 2))
    for angle, scale in [(30.0, 1.0), (-120.0, 0.6), (77.0, 1.7)]:
        A = C.paste_affine(angle, scale, (100, 100), (320, 240))
        err = C.affine_label_error(uv, A, (640, 480))
        assert np.nanmax(err) < 0.01 and np.isfinite(err).all()
    far = C.affine_label_error([[5.0, 5.0]], C.paste_affine(0, 1, (0, 0), (-50, -50)), (64, 64))
    assert np.isnan(far).all()


def test_cutouts_cut_by_the_frame_border_are_skipped(tmp_path):
    root = make_dotted_scene(tmp_path / "t", n=3)
    m = cv2.imread(str(root / "mask" / "000002_000000.png"), cv2.IMREAD_GRAYSCALE)
    m[:, :40] = 255  # the silhouette now reaches the left border of the frame
    io.write_image(root / "mask" / "000002_000000.png", m, overwrite=True)
    st = Counter()
    assert len(C.cutouts_from_scenes([root], stats=st)) == 2 and st["truncated"] == 1


def test_pool_streams_and_refreshes():
    seen = []

    def stream():
        for j in range(5):
            seen.append(j)
            yield f"bg{j}", np.full((40, 40, 3), j, np.uint8)

    pool = C.BackgroundPool(stream(), slots=2, reuse=3)
    rng = np.random.default_rng(0)
    assert seen == [0, 1]
    names = {pool.draw(i, rng)[0] for i in range(7)}
    assert seen == [0, 1, 2, 3] and names <= {"bg0", "bg1", "bg2", "bg3"}  # one new image every 3 draws
    with pytest.raises(ValueError, match="stream ended"):
        pool.draw(20, rng)


def test_cli_hull_from_mesh_vertices(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    root = make_dotted_scene(tmp_path / "m", n=2)
    for sub in ("mask", "mask_visib"):
        shutil.rmtree(root / sub)  # labels without masks: the hull must come from the mesh
    T = np.eye(4)
    T[:3, 3] = (0.0, 0.0, 1.0)
    io.write_scene_gt(root / "scene_gt.json", {0: [io.GTInstance(1, T)], 2: [io.GTInstance(1, T)]})
    mesh = trimesh.creation.box(extents=(200.0, 100.0, 40.0))  # mm, as BOP meshes
    mesh.export(tmp_path / "box.ply")
    out = tmp_path / "dr"
    assert C.main([str(root), "--backgrounds", "procedural", "--n", "3", "--out", str(out),
                   "--size", "160", "120", "--mesh", str(tmp_path / "box.ply")]) == 0
    rec = json.loads((out / "composites.json").read_text())
    assert {f["source"]["hull_from"] for f in rec["frames"].values()} == {"vertices"}
    assert len(io.BopScene(out).frame_ids) == 3
