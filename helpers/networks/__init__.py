"""Stage 5 (paper Section III-D): the object detector and the stacked-hourglass keypoint network.

The paper's path: ``detector`` and ``hourglass`` are the two networks (one detector pass, the heatmaps' integer
peaks), ``data`` the labelled frames and training datasets, ``training`` the loop (fixed steps, the last weights),
``checkpoint`` the weights files, ``predict`` the keypoints of a scene. They import only ``helpers.core`` and each
other.

Beyond the paper, each importing the paper's modules: ``augment`` (the augmented training datasets:
``AugmentedKeypointDataset``, ``AugmentedDetectionDataset``), ``zoom`` (the detector's second pass,
``detect_zoomed``), ``subpixel`` (sub-pixel heatmap peaks, ``decode_heatmaps_subpixel``), ``inference`` (the
prediction the pipeline runs: second pass, sub-pixel peaks, Conv+BN folded; ``predict_frame_refined``,
``predict_scene_refined``), ``validated_training`` (the loop the command line runs: validation that keeps the best
weights, curves, DDP; ``train_model_validated``), ``pretrained`` (a keypoint network and a detector on
ImageNet-pretrained EfficientNet-Lite0, kinds "efficientnet" and "efficientnet_detector"; its weights come from an
optional wheel), ``evaluation`` (validation scores and training curves, PCK and box IoU of predictions),
``distributed`` (DDP under ``torchrun``), ``network_tools`` (Conv+BN folding, FLOPs, a layer table) and ``toy`` (a
tiny labelled scene for tests). The command lines ``python -m helpers train`` and ``predict`` live in
``helpers.networks.cli`` (not imported here, so ``python -m helpers.networks.cli`` runs cleanly).

Imports ``helpers.core`` and this folder only, so ``core/`` plus this folder can be copied into a lab project.
"""

from .augment import (  # noqa: F401
    COLOR_STREAM,
    AugmentedDetectionDataset,
    AugmentedKeypointDataset,
    CropAugment,
    color_jitter,
    sample_rng,
    zoom_shift,
)
from .checkpoint import (  # noqa: F401
    CHECKPOINT_FORMAT,
    DETECTOR_KINDS,
    KEYPOINT_KINDS,
    KINDS,
    MODELS,
    build_model,
    detector_network_file,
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
    run_detector,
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
    heatmap_array,
    heatmap_loss,
    heatmap_to_crop,
)
from .inference import PEAK_BLUR_SIGMA, predict_frame_refined, predict_scene_refined  # noqa: F401
from .network_tools import count_flops, fold_conv_bn, for_inference, fuse_conv_bn, layer_table  # noqa: F401
from .predict import (  # noqa: F401
    frame_keypoints,
    frame_prediction,
    keypoint_crop,
    predict_frame,
    predict_scene,
    write_predictions,
)
from .pretrained import (  # noqa: F401
    EfficientNetCenterNet,
    EfficientNetDetectorConfig,
    EfficientNetKeypointConfig,
    EfficientNetKeypoints,
    EfficientNetLite0,
    imagenet_weights_path,
    load_imagenet_weights,
)
from .subpixel import decode_heatmaps_subpixel, taylor_step  # noqa: F401
from .toy import make_toy_scene  # noqa: F401
from .training import (  # noqa: F401
    Batches,
    TrainConfig,
    history_row,
    learning_rate,
    loss_of,
    make_room,
    prepare_model,
    select_device,
    train_model,
    train_step,
)
from .validated_training import train_model_validated  # noqa: F401
from .zoom import (  # noqa: F401
    SECOND_PASS_MIN_SCORE,
    detect_zoomed,
    visible_part,
    window_input,
    zoom_window,
    zoomed_sample,
)
