"""Several captures in one video: label it in segments, each from its own clicks and its own ``T_marker_obj``.

Beyond the paper, which films one video per capture (orientation, background, lighting) and labels each from
its own ~30 clicks. A real scene is also rearranged within one video (the label report flags the frames after
the move as ``object_moved``): each stretch between moves, an inclusive frame-id range ``(first, last)`` with one
click file, is a capture of its own; the segments are written as ONE scene, each segment's label report in
``label_report.json["segments"]``.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core import io
from .full_labels import label_scene_full, write_labels_full
from .label_report import label_report
from .labels import LabelSet, as_clicks
from .visibility import as_caster

__all__ = ["SegmentedLabels", "parse_frame_range", "check_segments", "label_segments", "segments_report",
           "write_segment_labels"]

_RANGE = re.compile(r"^\s*(\d+)\s*-\s*(\d+)\s*$")


def parse_frame_range(text) -> tuple[int, int]:
    """``"387-611"`` (or a pair) -> (387, 611), both frame ids included; ValueError naming a malformed one."""
    if isinstance(text, str):
        m = _RANGE.match(text)
        if m is None:
            raise ValueError(f"segment {text!r} is not a frame range FIRST-LAST of frame ids (e.g. 0-386)")
        first, last = int(m.group(1)), int(m.group(2))
    else:
        try:
            first, last = (int(v) for v in text)
        except (TypeError, ValueError):
            raise ValueError(f"segment {text!r} is not a frame range (first, last) of frame ids") from None
    if first < 0 or last < first:
        raise ValueError(f"segment {text!r}: the first frame ({first}) must be >= 0 and <= the last ({last})")
    return first, last


def _range_str(r: tuple[int, int]) -> str:
    return f"{r[0]}-{r[1]}"


def check_segments(clicks: Sequence[io.Clicks], ranges: Sequence[tuple[int, int]],
                   names: Sequence[str] | None = None) -> None:
    """Refuse (ValueError naming the value) a count of ranges other than of click files, a segment without
    clicks, overlapping segments, clicks on a frame outside their segment, or click files of different objects.

    ``clicks`` one io.Clicks per segment, ``ranges`` (first, last) each, ``names`` how to call the click files
    in messages (default "click file 1", ...).
    """
    names = list(names) if names is not None else [f"click file {i + 1}" for i in range(len(clicks))]
    if len(ranges) != len(clicks):
        raise ValueError(f"{len(clicks)} click files but {len(ranges)} segments "
                         f"({', '.join(_range_str(r) for r in ranges)}): give one frame range per click file")
    for c, r, name in zip(clicks, ranges, names):
        if not any(len(kps) for kps in c.frames.values()):
            raise ValueError(f"segment {_range_str(r)} has no clicks ({name} has none)")
        outside = [int(f) for f, kps in c.frames.items() if len(kps) and not r[0] <= int(f) <= r[1]]
        if outside:
            raise ValueError(f"{name}: clicks on frame {outside[0]}, outside its segment {_range_str(r)}"
                             + (f" (also frames {outside[1:]})" if len(outside) > 1 else ""))
    for i in range(len(ranges)):
        for j in range(i + 1, len(ranges)):
            lo, hi = max(ranges[i][0], ranges[j][0]), min(ranges[i][1], ranges[j][1])
            if lo <= hi:
                raise ValueError(f"segments {_range_str(ranges[i])} and {_range_str(ranges[j])} overlap "
                                 f"(frames {lo}-{hi}): each frame belongs to one segment")
    obj_ids = sorted({int(c.obj_id) for c in clicks})
    if len(obj_ids) > 1:
        raise ValueError(f"the click files are of different objects (obj_id {obj_ids}); label one object at a time")


@dataclass
class SegmentedLabels:
    """The labels of a video in segments: ``parts[i]`` (a LabelSet, its own ``T_marker_obj``) labels the frames
    of ``ranges[i]`` (first, last); ``outside`` lists the scene's frames in no segment (not labelled)."""

    ranges: list[tuple[int, int]]
    parts: list[LabelSet]
    outside: list[int] = field(default_factory=list)

    @property
    def frame_ids(self) -> np.ndarray:
        """(F,) every labelled frame id, sorted."""
        return np.sort(np.concatenate([p.frame_ids for p in self.parts]))

    def segment_of(self, fid: int) -> int:
        """The index of the segment holding frame ``fid``; ValueError where none does."""
        for i, (a, b) in enumerate(self.ranges):
            if a <= int(fid) <= b:
                return i
        raise ValueError(f"frame {fid} is in no segment ({', '.join(_range_str(r) for r in self.ranges)})")


def label_segments(scene, clicks: Sequence, ranges: Sequence, keypoints: io.Keypoints, mesh=None, *,
                   names: Sequence[str] | None = None, **label_kw) -> SegmentedLabels:
    """Label a video in segments: segment i is fitted from ``clicks[i]`` alone and labels only ``ranges[i]``.

    ``scene`` a BopScene or folder; ``clicks`` one io.Clicks (or click-file path, or frame -> keypoint -> uv)
    per segment; ``ranges`` one ``"first-last"`` or (first, last) frame-id range each, both included; ``mesh``
    and other keyword arguments as :func:`~.full_labels.label_scene_full`. Every input is checked
    (:func:`check_segments`) before anything is fitted.
    """
    scene = scene if isinstance(scene, io.BopScene) else io.BopScene(scene)
    if names is None:
        names = [str(c) if isinstance(c, (str, Path)) else f"click file {i + 1}" for i, c in enumerate(clicks)]
    clicks = [as_clicks(c) for c in clicks]
    ranges = [parse_frame_range(r) for r in ranges]
    check_segments(clicks, ranges, names)
    caster = as_caster(mesh)  # one for every segment
    parts = []
    for c, (a, b) in zip(clicks, ranges):
        frames = [f for f in scene.frame_ids if a <= f <= b]
        parts.append(label_scene_full(scene, c, keypoints, caster, frames=frames, **label_kw))
    outside = [int(f) for f in scene.frame_ids if not any(a <= f <= b for a, b in ranges)]
    return SegmentedLabels(ranges=ranges, parts=parts, outside=outside)


def segments_report(segmented: SegmentedLabels, scene, mesh=None, **report_kw) -> dict:
    """The label report of each segment (:func:`~.label_report.label_report`, keyword arguments passed on) and
    their union: ``segments`` (each report with its ``frame_range``), ``frames`` (every labelled frame's row),
    ``flagged`` (each flag's frames over all segments, plus ``outside_segments``), ``n_frames_labelled``."""
    reps = [{"frame_range": list(r), **label_report(part, scene, mesh, **report_kw)}
            for r, part in zip(segmented.ranges, segmented.parts)]
    frames = {k: v for rep in reps for k, v in rep["frames"].items()}
    flagged = {key: sorted({int(f) for rep in reps for f in rep["flagged"][key]}) for key in reps[0]["flagged"]}
    flagged["outside_segments"] = list(segmented.outside)
    return {"obj_id": reps[0]["obj_id"], "n_segments": len(reps), "n_frames_labelled": len(frames),
            "segments": reps, "frames": dict(sorted(frames.items(), key=lambda kv: int(kv[0]))), "flagged": flagged}


def write_segment_labels(segmented: SegmentedLabels, scene, out, mesh=None, *, report: dict | None = None,
                         **write_kw) -> Path:
    """Write the segments as ONE BOP scene under ``out`` (:func:`~.full_labels.write_labels_full`, keyword arguments
    passed on): every labelled frame with its own segment's pose, and ``report`` (:func:`segments_report`) as
    label_report.json. What is written is one LabelSet in frame order whose ``T_marker_obj`` is NaN (each segment
    has its own); every per-frame array (``T_cam_obj``, keypoints, ...) is exact."""
    parts = segmented.parts
    order = np.argsort(np.concatenate([p.frame_ids for p in parts]), kind="stable")

    def cat(name):
        return np.concatenate([getattr(p, name) for p in parts])[order]

    clicks = io.Clicks(parts[0].obj_id, dict(sorted((f, k) for p in parts for f, k in p.clicks.frames.items())))
    merged = LabelSet(obj_id=parts[0].obj_id, T_marker_obj=np.full((4, 4), np.nan), frame_ids=cat("frame_ids"),
                      T_cam_marker=cat("T_cam_marker"), T_cam_obj=cat("T_cam_obj"), keypoints=cat("keypoints"),
                      visible=cat("visible"), bbox_obj=cat("bbox_obj"), image_size=parts[0].image_size,
                      triangulation=parts[0].triangulation, clicks=clicks,
                      model_keypoints=parts[0].model_keypoints, no_pose=sorted(f for p in parts for f in p.no_pose))
    return write_labels_full(merged, scene, out, mesh, report=report, **write_kw)
