"""Evaluating compensators: metrics, the model-based baseline, ISO 9283 repeatability."""

from fourrrr.evaluation.baseline import Evaluation, baseline_compensators, baseline_study, evaluate, table
from fourrrr.evaluation.metrics import ErrorStats, error_stats, format_per_point, format_table_v, reduction_pct
from fourrrr.evaluation.repeatability import RepeatabilityResult, iso9283, iso_points, keyence_sensor, rp_stats

__all__ = [
    "ErrorStats",
    "Evaluation",
    "RepeatabilityResult",
    "baseline_compensators",
    "baseline_study",
    "error_stats",
    "evaluate",
    "format_per_point",
    "format_table_v",
    "iso9283",
    "iso_points",
    "keyence_sensor",
    "reduction_pct",
    "rp_stats",
    "table",
]
