"""Drivable free-space segmentation data: the class merge table, road data set readers, layout statistics.

scheme = get_scheme("default")              # background, ego_lane, other_lanes, obstacle (255 ignore)
data = load_road_dataset("bdd100k", "bdd100k", "val", scheme)
sample = data[0]                            # RoadSample: image (H, W, 3) uint8, labels (H, W) uint8
# metrics: freespace.eval.metrics (ConfusionMatrix, binary_drivable_iou); image readers: freespace.io.images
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
    load_camvid,
    load_cityscapes,
    load_idd,
    load_kitti_road,
    load_road_dataset,
    load_sample,
    read_bdd_labels,
)
from freespace.drive.labels import (
    DEFAULT_SCHEME,
    SCHEMES,
    LabelScheme,
    Obstacle,
    bdd_color_to_drivable_id,
    bdd_mask_to_drivable_id,
    camvid_to_classes,
    cityscapes_to_classes,
    colorize,
    get_scheme,
    idd_to_classes,
    kitti_to_classes,
    merge_bdd,
    overlay,
    rasterize_obstacles,
    standing_obstacles,
)
from freespace.drive.layouts import LayoutStats, compare_layouts, layout_prior, layout_statistics, read_layouts

__all__ = [
    "CONDITIONS",
    "DEFAULT_SCHEME",
    "FORMATS",
    "SCHEMES",
    "LabelScheme",
    "LayoutStats",
    "Obstacle",
    "RoadDataset",
    "RoadSample",
    "SampleRef",
    "bdd_color_to_drivable_id",
    "bdd_mask_to_drivable_id",
    "camvid_to_classes",
    "cityscapes_to_classes",
    "colorize",
    "compare_layouts",
    "concat_road_datasets",
    "conditions",
    "get_scheme",
    "idd_to_classes",
    "kitti_to_classes",
    "layout_prior",
    "layout_statistics",
    "load_bdd100k",
    "load_camvid",
    "load_cityscapes",
    "load_idd",
    "load_kitti_road",
    "load_road_dataset",
    "load_sample",
    "merge_bdd",
    "overlay",
    "rasterize_obstacles",
    "read_bdd_labels",
    "read_layouts",
    "standing_obstacles",
]
