"""Stage 5 (paper Section III-D): the object detector and the stacked-hourglass keypoint network.

The paper's path: ``detector`` and ``hourglass`` are the two networks, ``data`` the labelled frames and training
datasets, ``training`` the loop, ``checkpoint`` the weights files, ``predict`` the keypoints of a scene.

Beyond the paper: ``augment`` (training-time augmentation), ``zoom`` (the detector's second pass), ``subpixel``
(sub-pixel heatmap peaks), ``pretrained`` (a keypoint network on ImageNet-pretrained EfficientNet-Lite0, kind
"efficientnet"; its weights come from an optional wheel), ``evaluation`` (validation scores and training curves, PCK
and box IoU of predictions), ``distributed`` (DDP under ``torchrun``), ``network_tools`` (Conv+BN folding, FLOPs, a
layer table) and ``toy`` (a tiny labelled scene for tests). The command lines ``python -m helpers train`` and
``predict`` live in ``helpers.networks.cli`` (not imported here, so ``python -m helpers.networks.cli`` runs
cleanly).

Imports ``helpers.core`` and this folder only, so ``core/`` plus this folder can be copied into a lab project.
"""

from .augment import CropAugment, color_jitter, visible_part, zoom_shift  # noqa: F401
from .checkpoint import (  # noqa: F401
    CHECKPOINT_FORMAT,
    KEYPOINT_KINDS,
    KINDS,
    MODELS,
    build_model,
    keypoint_network_file,
    load_checkpoint,
    load_models,
    register_kind,
    save_checkpoint,
)
from .data import (  # noqa: F401
    DetectionDataset,
    KeypointDataset,
    LabelledFrame,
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
)
from .evaluation import box_iou, evaluate_scene, pck, plot_curves, read_curves, validate, write_curves  # noqa: F401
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
from .predict import predict_frame, predict_scene, write_predictions  # noqa: F401
from .pretrained import (  # noqa: F401
    EfficientNetKeypointConfig,
    EfficientNetKeypoints,
    EfficientNetLite0,
    imagenet_weights_path,
    load_imagenet_weights,
)
from .subpixel import taylor_step  # noqa: F401
from .toy import make_toy_scene  # noqa: F401
from .training import TrainConfig, select_device, train_model  # noqa: F401
from .zoom import window_input, zoom_window, zoomed_sample  # noqa: F401
