"""Every metric of the toolkit, in one place: plain functions and accumulators on arrays, no models, no files.

* :mod:`~freespace.eval.metrics.classification`: collision classification (accuracy and its Wilson interval, the
  paper's Figure 13 confusion matrix, expected calibration error);
* :mod:`~freespace.eval.metrics.segmentation`: drivable-space segmentation (a pixel confusion matrix, IoU per class,
  mIoU, binary drivable IoU, per-condition splits);
* :mod:`~freespace.eval.metrics.depth`: monocular depth (Eigen et al.'s AbsRel, SqRel, RMSE, RMSE log, delta
  accuracies; metric and median-scaled).
"""

from freespace.eval.metrics.classification import (
    Z95,
    Accuracy,
    accuracy,
    confusion_figure13,
    expected_calibration_error,
    markdown_confusion,
    wilson_interval,
)
from freespace.eval.metrics.depth import (
    DELTA_BASE,
    METRIC_NAMES,
    DepthEvaluation,
    DepthMetrics,
    depth_metrics,
    evaluate_depth,
    format_depth_metrics,
    mean_depth_metrics,
)
from freespace.eval.metrics.segmentation import (
    ALL,
    ConditionalConfusion,
    ConfusionMatrix,
    binary_drivable_iou,
    evaluate_by_condition,
)

__all__ = [
    "ALL",
    "DELTA_BASE",
    "METRIC_NAMES",
    "Z95",
    "Accuracy",
    "ConditionalConfusion",
    "ConfusionMatrix",
    "DepthEvaluation",
    "DepthMetrics",
    "accuracy",
    "binary_drivable_iou",
    "confusion_figure13",
    "depth_metrics",
    "evaluate_by_condition",
    "evaluate_depth",
    "expected_calibration_error",
    "format_depth_metrics",
    "markdown_confusion",
    "mean_depth_metrics",
    "wilson_interval",
]
