"""Drivable free-space segmentation data: the class merge table, road data set readers, segmentation metrics.

scheme = get_scheme("default")              # background, ego_lane, other_lanes, obstacle (255 ignore)
data = load_road_dataset("bdd100k", "bdd100k", "val", scheme)
sample = data[0]                            # RoadSample: image (H, W, 3) uint8, labels (H, W) uint8
cm = ConfusionMatrix(scheme.num_classes, scheme.ignore_index).update(pred, sample.labels)
"""

from freespace.drive.datasets import (
    CONDITIONS,
    FORMATS,
    RoadDataset,
    RoadSample,
    SampleRef,
    concat_road_datasets,
    conditions,
    load_bdd100k,
    load_cityscapes,
    load_kitti_road,
    load_road_dataset,
    load_sample,
    read_bdd_labels,
    read_kitti_calib,
    read_label_ids,
    read_label_rgb,
    read_rgb,
)
from freespace.drive.labels import (
    DEFAULT_SCHEME,
    SCHEMES,
    LabelScheme,
    Obstacle,
    bdd_color_to_drivable_id,
    bdd_mask_to_drivable_id,
    cityscapes_to_classes,
    colorize,
    get_scheme,
    kitti_to_classes,
    merge_bdd,
    overlay,
    rasterize_obstacles,
    standing_obstacles,
)
from freespace.drive.layouts import LayoutStats, compare_layouts, layout_prior, layout_statistics, read_layouts
from freespace.drive.metrics import (
    ConditionalConfusion,
    ConfusionMatrix,
    binary_drivable_iou,
    evaluate_by_condition,
)

__all__ = [
    "CONDITIONS",
    "DEFAULT_SCHEME",
    "FORMATS",
    "SCHEMES",
    "ConditionalConfusion",
    "ConfusionMatrix",
    "LabelScheme",
    "LayoutStats",
    "Obstacle",
    "RoadDataset",
    "RoadSample",
    "SampleRef",
    "bdd_color_to_drivable_id",
    "bdd_mask_to_drivable_id",
    "binary_drivable_iou",
    "cityscapes_to_classes",
    "colorize",
    "compare_layouts",
    "concat_road_datasets",
    "conditions",
    "evaluate_by_condition",
    "get_scheme",
    "kitti_to_classes",
    "layout_prior",
    "layout_statistics",
    "load_bdd100k",
    "load_cityscapes",
    "load_kitti_road",
    "load_road_dataset",
    "load_sample",
    "merge_bdd",
    "overlay",
    "rasterize_obstacles",
    "read_bdd_labels",
    "read_kitti_calib",
    "read_label_ids",
    "read_label_rgb",
    "read_layouts",
    "read_rgb",
    "standing_obstacles",
]
