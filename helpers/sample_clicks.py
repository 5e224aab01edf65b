"""The workbook's sample clicks: how ``data_samples/clicks/*.json`` were made, and how to make them again.

The committed click files of the sample training videos are simulated, not a human's: the frames and keypoints
that :func:`helpers.labeling.choose_click_frames` picks on the rendered twin, clicked by
:func:`helpers.labeling.simulate_clicks` (the true projection plus Gaussian noise). Each file records the
renderer version it was made from; after the samples' renderer changes, run :func:`make_sample_click_files` in
quick mode (``WORKBOOK_QUICK=1``: the quick render's frame ids exist in the full render too).
"""

from __future__ import annotations

from pathlib import Path

from .core import config, io
from .labeling import choose_click_frames, simulate_clicks

__all__ = ["SAMPLE_CLICK_SCENES", "write_sample_clicks", "make_sample_click_files"]

#: The sample videos with committed clicks (seeds 0, 1, 2).
SAMPLE_CLICK_SCENES = ("train_a", "train_b", "train_c")


def write_sample_clicks(scene, keypoints: io.Keypoints, mesh, out, n_frames: int = 5, n_keypoints: int = 6,
                        noise_px: float = 2.0, seed: int = 0, overwrite: bool = False) -> Path:
    """Write a simulated click file for a sample video (how data_samples/clicks/*.json were made): the frames and
    keypoints of :func:`~helpers.labeling.choose_click_frames` over ``scene`` (use the quick render: its frame ids
    exist in the full render too), the clicks of :func:`~helpers.labeling.simulate_clicks` (``noise_px``,
    ``seed``), and a ``note`` saying so.
    """
    scene = scene if isinstance(scene, io.BopScene) else io.BopScene(scene)
    frames, ks = choose_click_frames(scene, keypoints, mesh, n_frames=n_frames, n_keypoints=n_keypoints)
    clicks = simulate_clicks(scene, keypoints, frames, ks, noise_px=noise_px, seed=seed)
    manifest = scene.root.parent / ".complete"
    renderer = io.read_json(manifest).get("renderer") if manifest.is_file() else None
    data = {
        "note": (f"simulated clicks, not a human's: ground-truth projection of keypoints {ks} in frames {frames} of "
                 f"the rendered twin scene '{scene.root.name}' plus {noise_px:g} px Gaussian noise (seed {seed}); made "
                 "by helpers.sample_clicks.write_sample_clicks"),
        "made_from": {"scene": scene.root.name, "renderer": renderer, "noise_px": noise_px, "seed": seed},
        "obj_id": int(clicks.obj_id),
        "frames": {str(f): {str(k): [round(float(x), 3) for x in uv] for k, uv in kps.items()}
                   for f, kps in clicks.frames.items()},
    }
    return io.write_json(out, data, overwrite=overwrite)


def make_sample_click_files(generated=None, out=None, overwrite: bool = True) -> list[Path]:
    """(Re)make data_samples/clicks/<scene>.json for the sample training videos (seeds 0, 1, 2).

    Run it on the quick render (``WORKBOOK_QUICK=1``): its frame ids exist in the full render too. The files
    record the renderer version they were made from; re-run this after the samples' renderer changes.
    """
    generated = Path(generated) if generated is not None else config.GENERATED
    out = Path(out) if out is not None else config.DATA_SAMPLES / "clicks"
    kp = io.read_keypoints(config.DATA_SAMPLES / "models" / "obj_000001_keypoints.json")
    mesh = io.read_mesh(config.DATA_SAMPLES / "models" / "obj_000001.ply")
    return [write_sample_clicks(generated / name, kp, mesh, out / f"{name}.json", seed=i, overwrite=overwrite)
            for i, name in enumerate(SAMPLE_CLICK_SCENES)]
