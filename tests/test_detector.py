"""Tests of helpers.detector: crops and their inverse, targets <-> decoding, loss, IoU, shapes."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers.networks.detector import (
    CenterNet,
    DetectorConfig,
    box_center_side,
    crop_image,
    crop_to_frame,
    decode_detection,
    detector_input,
    detector_loss,
    detector_targets,
    frame_to_crop,
    square_crop,
)
from helpers.networks.evaluation import box_iou
from helpers.networks.zoom import window_input, zoom_window


def test_square_crop_hand_case():
    # box x 10..49, y 20..39 (w 40, h 20): centre (29.5, 29.5), side 40 at margin 1 -> a pure shift by (10, 10)
    assert box_center_side([10, 20, 40, 20], margin=1.0) == (29.5, 29.5, 40.0)
    A = square_crop([10, 20, 40, 20], out_size=40, margin=1.0)
    assert np.allclose(A, [[1, 0, -10], [0, 1, -10]])
    assert np.allclose(frame_to_crop([[29.5, 29.5], [10, 20]], A), [[19.5, 19.5], [0, 10]])
    # twice the margin halves the scale, the centre stays at the crop centre
    A2 = square_crop([10, 20, 40, 20], out_size=40, margin=2.0)
    assert np.allclose(frame_to_crop([[29.5, 29.5]], A2), [[19.5, 19.5]])
    assert A2[0, 0] == pytest.approx(0.5)


@settings(max_examples=30, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(0.5, 2.0), st.floats(-0.2, 0.2), st.floats(5, 300), st.floats(5, 300))
def test_crop_to_frame_inverts_frame_to_crop(rot, scale, shift, w, h):
    A = square_crop([30.0, 40.0, w, h], 128, 1.25, rotation=rot, scale=scale, shift=(shift, -shift))
    uv = np.random.default_rng(0).uniform(0, 640, (6, 2))
    assert np.allclose(crop_to_frame(frame_to_crop(uv, A), A), uv, atol=1e-8)


def test_crop_image_puts_pixels_where_the_affine_says():
    img = np.zeros((120, 160, 3), np.uint8)
    img[50, 70] = 255
    A = square_crop([60, 40, 30, 30], out_size=60, margin=1.0)  # scale 2: pixel (70, 50) -> crop pixel
    crop = crop_image(img, A, 60)
    target = frame_to_crop([[70, 50]], A)[0]
    v, u = np.unravel_index(crop[..., 0].argmax(), crop.shape[:2])
    assert abs(u - target[0]) <= 0.5 and abs(v - target[1]) <= 0.5
    # the bilinear blob's intensity-weighted centre is the mapped point
    ys, xs = np.nonzero(crop[..., 0])
    wts = crop[ys, xs, 0].astype(float)
    assert np.allclose([np.average(xs, weights=wts), np.average(ys, weights=wts)], target, atol=0.05)


def test_bad_boxes():
    with pytest.raises(ValueError, match="w, h > 0"):
        square_crop([0, 0, 0, 10], 64)


def test_box_iou_hand_cases():
    assert box_iou([0, 0, 10, 10], [0, 0, 10, 10]) == pytest.approx(1.0)
    assert box_iou([0, 0, 10, 10], [5, 0, 10, 10]) == pytest.approx(50 / 150)
    assert box_iou([0, 0, 10, 10], [20, 20, 5, 5]) == 0.0


def _ideal_output(t: dict, cfg: DetectorConfig) -> torch.Tensor:
    out = torch.full((1, 5, cfg.out_h, cfg.out_w), -20.0)
    ix, iy = t["index"]
    out[0, 0, iy, ix] = 5.0
    out[0, 1:3, iy, ix] = torch.from_numpy(t["size"])
    off = np.clip(t["offset"], 1e-6, 1 - 1e-6)
    out[0, 3:5, iy, ix] = torch.from_numpy(np.log(off / (1 - off)))
    return out


@pytest.mark.parametrize("stride", [2, 4])
def test_targets_decode_round_trip(stride):
    cfg = DetectorConfig(stride=stride, in_w=160, in_h=120)
    frame = np.zeros((480, 640, 3), np.uint8)
    _, (sx, sy) = detector_input(frame, cfg)
    assert (sx, sy) == (0.25, 0.25)
    box_frame = np.array([203.0, 117.0, 151.0, 96.0])
    box_in = box_frame * [sx, sy, sx, sy]
    t = detector_targets(box_in, cfg)
    assert t["valid"] and t["heatmap"].shape == (cfg.out_h, cfg.out_w)
    assert t["heatmap"][t["index"][1], t["index"][0]] == pytest.approx(1.0)
    det = decode_detection(_ideal_output(t, cfg), cfg, scale=(sx, sy))[0]
    assert np.allclose(det["bbox"], box_frame, atol=1e-3)
    assert det["score"] == pytest.approx(torch.sigmoid(torch.tensor(5.0)).item())


def test_network_shape_and_loss():
    cfg = DetectorConfig(width=8)
    net = CenterNet(cfg)
    out = net(torch.rand(2, 3, 120, 160))
    assert out.shape == (2, 5, 30, 40)
    t = [detector_targets(b, cfg) for b in ([40, 30, 50, 40], [10, 10, 30, 60])]
    args = [torch.from_numpy(np.stack([d[k] for d in t])) for k in ("heatmap", "size", "offset", "index")]
    loss = detector_loss(out, *args, torch.tensor([True, True]))
    loss = loss.detach()
    assert loss.ndim == 0 and float(loss) > 0
    perfect = torch.cat([_ideal_output(d, cfg) for d in t])
    assert float(detector_loss(perfect, *args, torch.tensor([True, True]))) < float(loss) / 10
    with pytest.raises(ValueError, match=r"input must be \(B, 3, 120, 160\)"):
        net(torch.rand(1, 3, 480, 640))
    with pytest.raises(ValueError, match="multiple of 8"):
        DetectorConfig(in_w=150)


def test_zoom_window_hand_case():
    cfg = DetectorConfig(in_w=160, in_h=120)
    # box 100 x 30 at (200, 300): width rules (30 * 4/3 = 40 < 100); zoom 2 -> 200 x 150 centred on (250, 315)
    assert zoom_window([200, 300, 100, 30], cfg, 2.0) == (150, 240, 200, 150)
    # a tall box: its height in the 4:3 aspect rules (90 * 4/3 = 120)
    assert zoom_window([0, 0, 30, 90], cfg, 1.0) == (-45, 0, 120, 90)
    # never bigger than the frame (in the detector's aspect), and moved by a fraction of the box
    assert zoom_window([0, 0, 600, 400], cfg, 3.0, frame_size=(640, 480))[2:] == (640, 480)
    assert zoom_window([200, 300, 100, 30], cfg, 2.0, center_shift=(0.1, -0.2))[:2] == (160, 234)


def test_window_input_maps_boxes_exactly_and_pads_black():
    cfg = DetectorConfig(in_w=160, in_h=120)
    frame = np.zeros((480, 640, 3), np.uint8)
    frame[200:260, 300:380] = 255  # a white box x 300..379, y 200..259
    win = (260, 170, 320, 240)  # half scale
    small, (sx, sy) = window_input(frame, win, cfg)
    assert small.shape == (120, 160, 3) and (sx, sy) == (0.5, 0.5)
    ys, xs = np.nonzero(small[..., 0] > 127)
    assert (xs.min(), xs.max(), ys.min(), ys.max()) == (20, 59, 15, 44)  # (300 - 260) / 2 .. , (200 - 170) / 2 ..
    # decoding a box found in the window and adding the window's corner gives the frame box
    box_in = np.array([20.0, 15.0, 40.0, 30.0])
    det = decode_detection(_ideal_output(detector_targets(box_in, cfg), cfg), cfg, scale=(sx, sy))[0]
    assert np.allclose(np.add(det["bbox"], [win[0], win[1], 0, 0]), [300, 200, 80, 60], atol=1e-3)
    # beyond the frame: black
    edge, _ = window_input(frame + 50, (-80, -60, 320, 240), cfg)
    assert edge[:20, :].max() == 0 and edge[40:, 60:].min() == 50


def test_zoom_config_is_checked():
    with pytest.raises(ValueError, match="zoom must be 0"):
        DetectorConfig(zoom=0.5)


class _ThresholdDetector(torch.nn.Module):
    """A stand-in network: the box of the bright pixels of its input, as an ideal CenterNet output."""

    def __init__(self, cfg):
        super().__init__()
        self.config = cfg
        self.calls = []
        self.w = torch.nn.Parameter(torch.zeros(1))

    def forward(self, x):
        m = x[0, 0].numpy() > 0.5
        ys, xs = np.nonzero(m)
        self.calls.append(x.shape)
        box = [xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1]
        return _ideal_output(detector_targets(box, self.config), self.config)


def test_detect_second_pass_refines_in_the_window():
    from helpers.networks.detector import detect
    from helpers.networks.zoom import detect_zoomed

    frame = np.zeros((480, 640, 3), np.uint8)
    frame[203:299, 211:362] = 255  # box (211, 203, 151, 96): not a multiple of the 4x downscale
    one = detect_zoomed(frame, _ThresholdDetector(DetectorConfig(in_w=160, in_h=120, zoom=0.0)))
    net = _ThresholdDetector(DetectorConfig(in_w=160, in_h=120, zoom=1.5))
    paper = detect(frame, net)  # the paper's one pass, whatever the config's zoom
    assert len(net.calls) == 1 and paper == {"bbox": one["bbox"], "score": one["score"]}
    two = detect_zoomed(frame, net)
    assert len(net.calls) == 3 and one["bbox"] == one["first"] and two["first"] == paper["bbox"]
    truth = [211, 203, 151, 96]
    assert box_iou(two["bbox"], truth) > box_iou(one["bbox"], truth) - 1e-9
    assert np.allclose(two["bbox"], truth, atol=1.0)
