"""Tests of helpers.compositing.lookalikes: the jigsaw keeps the object's pixels and loses its outline, the
look-alikes leave the object's paste and labels exactly as the effects compositor makes them, the command line's
--lookalikes, and bad settings."""

from collections import Counter

import numpy as np
import pytest
from test_compositing import flat_background, make_dotted_scene

from helpers import compositing as C
from helpers.core import io


@pytest.fixture(scope="module")
def cutouts(tmp_path_factory):
    return C.cutouts_from_scenes([make_dotted_scene(tmp_path_factory.mktemp("dotted") / "scene", n=3)])


def test_the_jigsaw_moves_the_object_s_pixels_and_turns_its_tiles():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (12, 12, 3), dtype=np.uint8)  # 3 x 3 tiles of 4 px: no resize
    alpha = np.full((12, 12), 255, np.uint8)
    alpha[:4, :4] = 0
    out_rgb, out_alpha = C.jigsaw(rgb, alpha, 3, np.random.default_rng(1))
    assert out_rgb.shape == (12, 12, 3) and out_alpha.shape == (12, 12)
    # the same pixels (a permutation of whole tiles, each turned), in another order
    np.testing.assert_array_equal(np.sort(out_rgb.reshape(-1, 3), axis=0), np.sort(rgb.reshape(-1, 3), axis=0))
    assert np.count_nonzero(out_alpha) == np.count_nonzero(alpha)
    assert not np.array_equal(out_rgb, rgb)
    tiles_in = {rgb[r:r + 4, c:c + 4].tobytes() for r in range(0, 12, 4) for c in range(0, 12, 4)}
    for r in range(0, 12, 4):
        for c in range(0, 12, 4):
            tile = out_rgb[r:r + 4, c:c + 4]
            assert any(np.rot90(tile, -t).tobytes() in tiles_in for t in range(4))  # a source tile, turned


def test_a_palette_patch_shows_only_the_object_s_pixels():
    rgb = np.zeros((40, 60, 3), np.uint8)
    rgb[..., 0] = 200  # the object is red; what the alpha leaves out is green
    alpha = np.zeros((40, 60), np.uint8)
    alpha[5:35, 10:50] = 255
    rgb[alpha == 0] = (0, 200, 0)
    for seed in range(5):
        prgb, palpha = C.palette_patch(rgb, alpha, 32, np.random.default_rng(seed))
        assert prgb.shape == (32, 32, 3) and palpha.shape == (32, 32) and np.count_nonzero(palpha) > 0
        shown = prgb[palpha > 0].astype(int)
        assert np.all(shown[:, 0] > shown[:, 1])  # red, or a blend that is mostly red at the silhouette's edge


def test_the_object_and_its_labels_are_the_effects_compositor_s(cutouts):
    """Same seed and index: the same paste, labels and object pixels; the look-alikes only change the rest."""
    none = C.ColorJitter(0.0, (1, 1), (1, 1), (1, 1))
    common = dict(size=(256, 256), obj_jitter=none, bg_jitter=none, p_blur=0.0, p_edge_blend=0.0, p_noise=0.0)
    effects = C.EffectsCompositor(cutouts, flat_background(), C.EffectsConfig(**common), seed=3)
    stats = Counter()
    looks = C.LookalikeCompositor(cutouts, flat_background(), C.LookalikeConfig(p_lookalike=1.0, **common), seed=3,
                                  stats=stats)
    changed, kinds = 0, set()
    for i in range(6):
        a, b = effects(i), looks(i)
        np.testing.assert_array_equal(a.keypoints, b.keypoints)
        np.testing.assert_array_equal(a.mask_visib, b.mask_visib)
        assert a.bbox_obj == b.bbox_obj and a.bbox_visib == b.bbox_visib
        np.testing.assert_array_equal(a.rgb[a.mask_visib], b.rgb[b.mask_visib])
        assert 1 <= len(b.record["lookalikes"]) <= 3
        kinds |= {r["kind"] for r in b.record["lookalikes"]}
        changed += np.count_nonzero(np.any(a.rgb != b.rgb, axis=2) & ~a.mask_visib)
    assert changed > 0 and stats["lookalikes"] >= 6
    assert kinds == {"jigsaw", "palette"}


def test_the_command_line_draws_lookalikes(tmp_path, cutouts):
    scene = make_dotted_scene(tmp_path / "scene", n=3)
    out = tmp_path / "composites"
    assert C.main([str(scene), "--backgrounds", "procedural", "--n", "4", "--seed", "1", "--out", str(out),
                   "--size", "128", "96", "--lookalikes"]) == 0
    rows = io.read_json(out / "composites.json")["frames"].values()
    assert sum(len(r["lookalikes"]) for r in rows) > 0


@pytest.mark.parametrize("bad, message", [({"p_lookalike": 1.5}, r"p_lookalike must be in \[0, 1\]; got 1.5"),
                                          ({"max_lookalikes": 0}, r"max_lookalikes must be >= 1; got 0"),
                                          ({"lookalike_size": (1.0, 0.5)}, r"lookalike_size must be 0 < lo <= hi"),
                                          ({"jigsaw_tiles": (1, 3)}, r"jigsaw_tiles must be 2 <= lo <= hi")])
def test_bad_settings_are_refused_naming_the_value(bad, message):
    with pytest.raises(ValueError, match=message):
        C.LookalikeConfig(**bad)


def test_the_compositor_needs_its_config(cutouts):
    with pytest.raises(ValueError, match="config must be a LookalikeConfig.*got EffectsConfig"):
        C.LookalikeCompositor(cutouts, flat_background(), C.EffectsConfig())
