"""Stage 5 (paper Section III-D): the object detector and the stacked-hourglass keypoint network.

``detector`` and ``hourglass`` are the two networks, ``data`` the labelled frames and training datasets,
``training`` the loop (one device, or DDP under ``torchrun``), ``checkpoint`` the weights files, ``predict`` the
keypoints of a scene and their evaluation; beyond the paper, ``network_tools`` (Conv+BN folding, FLOPs, a layer
table) and ``toy`` (a tiny labelled scene for tests). The command line ``python -m helpers train`` lives in
``helpers.networks.cli`` (not imported here, so ``python -m helpers.networks.cli`` runs it cleanly).

Imports ``helpers.core`` and this folder only, so ``core/`` plus this folder can be copied into a lab project.
"""

from .checkpoint import (  # noqa: F401
    CHECKPOINT_FORMAT,
    KINDS,
    build_model,
    load_checkpoint,
    load_models,
    save_checkpoint,
)
from .data import (  # noqa: F401
    CropAugment,
    DetectionDataset,
    KeypointDataset,
    LabelledFrame,
    color_jitter,
    mix_items,
    read_labelled_frames,
    rgb_path,
    scene_frame_ids,
)
from .detector import (  # noqa: F401
    RGB_MEAN,
    RGB_STD,
    CenterNet,
    DetectorConfig,
    box_center_side,
    box_iou,
    crop_image,
    crop_to_frame,
    decode_detection,
    detect,
    detector_input,
    detector_loss,
    detector_targets,
    frame_to_crop,
    image_to_tensor,
    square_crop,
    window_input,
    zoom_window,
)
from .hourglass import (  # noqa: F401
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
from .network_tools import count_flops, fuse_conv_bn, layer_table  # noqa: F401
from .predict import (  # noqa: F401
    evaluate_scene,
    main_predict,
    pck,
    predict_frame,
    predict_scene,
    write_predictions,
)
from .toy import make_toy_scene  # noqa: F401
from .training import (  # noqa: F401
    TrainConfig,
    plot_curves,
    read_curves,
    select_device,
    train_model,
    write_curves,
)
