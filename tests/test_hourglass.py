"""Tests of helpers.hourglass: network shapes, Gaussian targets, integer and sub-pixel decoding, loss, BN folding,
FLOPs."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers.networks.hourglass import (
    Hourglass,
    HourglassConfig,
    Residual,
    StackedHourglass,
    crop_to_heatmap,
    decode_heatmaps,
    gaussian_heatmaps,
    heatmap_loss,
    heatmap_to_crop,
)
from helpers.networks.network_tools import count_flops, fuse_conv_bn
from helpers.networks.subpixel import decode_heatmaps_subpixel


@pytest.mark.parametrize("stride,n_stacks,depth", [(4, 2, 3), (2, 1, 2), (4, 3, 1)])
def test_stacked_hourglass_shapes(stride, n_stacks, depth):
    cfg = HourglassConfig(n_keypoints=7, n_stacks=n_stacks, features=16, depth=depth, in_size=64, stride=stride)
    net = StackedHourglass(cfg)
    out = net(torch.rand(2, 3, 64, 64))
    assert out.shape == (2, n_stacks, 7, 64 // stride, 64 // stride)
    assert cfg.heatmap_size == 64 // stride


def test_blocks_keep_resolution():
    assert Residual(8, 16)(torch.rand(1, 8, 12, 12)).shape == (1, 16, 12, 12)
    assert Hourglass(3, 8)(torch.rand(1, 8, 16, 16)).shape == (1, 8, 16, 16)


def test_config_and_input_errors():
    with pytest.raises(ValueError, match="divisible by 2\\*\\*depth"):
        HourglassConfig(in_size=64, stride=4, depth=5)
    with pytest.raises(ValueError, match="stride"):
        HourglassConfig(stride=3)
    net = StackedHourglass(HourglassConfig(features=16, depth=2, in_size=64))
    with pytest.raises(ValueError, match=r"input must be \(B, 3, 64, 64\)"):
        net(torch.rand(1, 3, 32, 32))


def test_coordinate_maps_hand_case():
    # stride 4: heatmap pixel 0 covers crop pixels 0..3, whose centre is crop coordinate 1.5
    assert np.allclose(crop_to_heatmap([[1.5, 5.5]], 4), [[0.0, 1.0]])
    assert np.allclose(heatmap_to_crop([[0.0, 1.0]], 4), [[1.5, 5.5]])


def test_gaussian_heatmaps_values():
    hm = gaussian_heatmaps([[3, 2], [1.5, 1], [0, 0]], [1, 1, 0], 6, sigma=1.0)
    assert hm.shape == (3, 6, 6) and hm.dtype == np.float32
    assert hm[0, 2, 3] == pytest.approx(1.0)
    assert hm[0, 2, 4] == pytest.approx(np.exp(-0.5))  # one pixel right: exp(-1 / (2 sigma^2))
    assert hm[0, 3, 4] == pytest.approx(np.exp(-1.0))
    assert hm[1, 1, 1] == pytest.approx(np.exp(-0.125)) and hm[1, 1, 2] == pytest.approx(np.exp(-0.125))
    assert not hm[2].any()  # invisible keypoint: empty map
    with pytest.raises(ValueError, match="visible has 1 entries for 2 keypoints"):
        gaussian_heatmaps([[0, 0], [1, 1]], [1], 4, 1.0)
    with pytest.raises(ValueError, match="sigma"):
        gaussian_heatmaps([[0, 0]], [1], 4, 0.0)


@settings(max_examples=40, deadline=None)
@given(st.floats(2.0, 29.0), st.floats(2.0, 29.0), st.floats(0.8, 3.0))
def test_decode_is_subpixel_exact_on_gaussians(x, y, sigma):
    hm = gaussian_heatmaps([[x, y]], [1], 32, sigma)
    got = decode_heatmaps_subpixel(hm)[0]
    assert abs(got[0] - x) < 1e-3 and abs(got[1] - y) < 1e-3
    assert got[2] == pytest.approx(hm.max())
    coarse = decode_heatmaps(hm)[0]  # the paper's integer peak
    assert coarse[0] == round(coarse[0]) and abs(coarse[0] - x) <= 0.5 + 1e-9
    assert coarse[2] == got[2]


def test_decode_batches_and_borders():
    rng = np.random.default_rng(0)
    xy = rng.uniform(3, 28, (2, 5, 2))
    hm = np.stack([gaussian_heatmaps(p, np.ones(5), 32, 1.5) for p in xy])
    out = decode_heatmaps_subpixel(torch.from_numpy(hm))
    assert out.shape == (2, 5, 3)
    assert np.abs(out[..., :2] - xy).max() < 1e-3
    coarse = decode_heatmaps(torch.from_numpy(hm))  # the paper's integer peaks, the same confidences
    assert coarse.shape == (2, 5, 3) and (coarse[..., :2] == np.round(coarse[..., :2])).all()
    assert np.abs(coarse[..., :2] - xy).max() <= 0.5 + 1e-9 and np.array_equal(coarse[..., 2], out[..., 2])
    # blur keeps a Gaussian peak where it is (a symmetric smoothing), to ~0.01 px
    assert np.abs(decode_heatmaps_subpixel(hm, blur_sigma=1.0)[..., :2] - xy).max() < 0.02
    edge = gaussian_heatmaps([[0.0, 10.0]], [1], 16, 1.0)
    assert np.allclose(decode_heatmaps_subpixel(edge)[0, :2], [0.0, 10.0])  # at the border: the argmax is kept
    noisy = hm + rng.normal(0, 0.01, hm.shape)
    assert np.abs(decode_heatmaps_subpixel(noisy, blur_sigma=1.0)[..., :2] - xy).max() < 0.25
    for decode in (decode_heatmaps, decode_heatmaps_subpixel):
        with pytest.raises(ValueError, match="heatmaps must be"):
            decode(np.zeros((4, 4)))


def test_heatmap_loss_supervises_every_stack():
    net = StackedHourglass(HourglassConfig(n_keypoints=3, features=16, depth=2, in_size=32, stride=2))
    pred = net(torch.rand(2, 3, 32, 32))
    target = torch.zeros(2, 3, 16, 16)
    assert float(heatmap_loss(target[:, None].repeat(1, 2, 1, 1, 1), target)) == 0.0
    loss = heatmap_loss(pred, target)
    loss.backward()
    assert net.outs[0].weight.grad.abs().sum() > 0  # the first stack's head is supervised too
    with pytest.raises(ValueError, match="does not match target"):
        heatmap_loss(pred, target[:, :2])


def test_fuse_conv_bn_keeps_outputs():
    torch.manual_seed(0)
    net = StackedHourglass(HourglassConfig(n_keypoints=4, features=16, depth=2, in_size=32, stride=4))
    net.train()
    for _ in range(3):  # give BatchNorm non-trivial running statistics
        net(torch.rand(4, 3, 32, 32) * 2)
    with pytest.raises(ValueError, match="eval mode"):
        fuse_conv_bn(net)
    net.eval()
    x = torch.rand(2, 3, 32, 32)
    ref = net(x).detach()
    fuse_conv_bn(net)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in net.modules())
    assert torch.allclose(net(x), ref, atol=1e-4)


def test_count_flops_hand_case():
    conv = torch.nn.Conv2d(3, 8, 3, padding=1)
    assert count_flops(conv, torch.rand(1, 3, 10, 10)) == 2 * 27 * 8 * 100
    assert count_flops(torch.nn.Linear(5, 2), torch.rand(1, 5)) == 2 * 5 * 2


def test_heatmap_loss_foreground_weight_hand_case():
    target = torch.zeros(1, 1, 4, 4)
    target[0, 0, 1, 2] = 1.0
    pred = torch.zeros(1, 1, 1, 4, 4)
    plain = float(heatmap_loss(pred, target))
    assert plain == pytest.approx(1000.0 / 16)  # one pixel off by 1, mean over 16 pixels, x 1000
    assert float(heatmap_loss(pred, target, fg_weight=10.0)) == pytest.approx(11 * plain)
    assert float(heatmap_loss(target[:, None], target, fg_weight=10.0)) == 0.0

