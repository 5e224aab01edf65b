"""The command line: ``python -m helpers <step> ...``; ``python -m helpers --help`` lists the steps.

Each step lives in its module as ``main(argv)`` (or a named function) and is imported only when called, so a
missing optional dependency of one step never breaks another.
"""

from __future__ import annotations

import importlib
import sys

# step -> (module, function, one-line help)
COMMANDS: dict[str, tuple[str, str, str]] = {
    "twin": ("helpers.twin.cli", "main", "render a synthetic capture video (BOP scene) with exact ground truth"),
    "samples": ("helpers.twin.samples", "main_samples", "render data_samples/generated from their seeds"),
    "calibrate": ("helpers.calibration.cli", "main_calibrate", "calibrate a camera from checkerboard images"),
    "marker-poses": ("helpers.calibration.cli", "main_marker_poses", "T_cam_marker for every frame of a scene"),
    "label": ("helpers.labeling.cli", "main", "clicks -> T_marker_obj -> labels for every frame"),
    "composite": ("helpers.compositing.cli", "main", "paste labelled cut-outs on background photos"),
    "train": ("helpers.networks.cli", "main", "train the detector and the hourglass keypoint network"),
    "predict": ("helpers.networks.cli", "main_predict", "run the trained networks on a scene"),
    "estimate": ("helpers.pipeline", "estimate", "poses from predicted keypoints (PnP / Horn) -> BOP19 CSV"),
    "evaluate": ("helpers.pipeline", "evaluate", "score a BOP19 results CSV against a scene's ground truth"),
    "renders": ("helpers.twin.cli", "main_renders", "render a mesh in random settings: training views with labels"),
    "real": ("helpers.real_frames", "main", "the whole pipeline on real LM-O frames, scored on a held-out arrangement"),
    "demo": ("helpers.demo", "main", "the whole pipeline on data_samples/ (or your data), with a report"),
}


def usage() -> str:
    lines = ["usage: python -m helpers <step> [options]", "", "steps:"]
    lines += [f"  {name:<13} {help_}" for name, (_, _, help_) in COMMANDS.items()]
    lines += ["", "python -m helpers <step> --help shows a step's options."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"unknown step {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    module_name, func_name, _ = COMMANDS[name]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as e:
        if e.name == module_name:
            print(f"step {name!r} is not built yet ({module_name} does not exist)", file=sys.stderr)
            return 3
        raise
    try:
        return int(getattr(module, func_name)(rest) or 0)
    except (ValueError, FileNotFoundError, FileExistsError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
