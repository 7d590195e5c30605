"""Intention labels for the three worlds (paper 3.2.4): rules, DTW clustering, auto-checks.

numpy/scipy, with the per-step loops compiled by numba (kernels.py): no torch, no
MuJoCo, no env imports. Each world has a batch API over whole trajectories
((T, n, ...) -> (T, n) int64) and an online, per-step labeller for the envs, both
through the same kernel; labels index the world's intent tuple and NO_LABEL (-1)
marks a robot that is not alive.
"""

from iso_mj.intent.checks import CheckResult, auto_check_collection, auto_check_navigation
from iso_mj.intent.dtw import (
    DEFENSE_INTENTS,
    FEATURE_NAMES,
    FORMAT_VERSION,
    DefenseClusterLabeller,
    DefenseOnlineLabeller,
    DefenseParams,
    DefenseTrajectory,
    LabellerFileError,
    auto_check_defense,
    defense_features,
    dtw_distances,
    name_windows,
    sliding_windows,
    trajectory_features,
)
from iso_mj.intent.rules import (
    COLLECTION_INTENTS,
    NAVIGATION_INTENTS,
    NO_LABEL,
    CollectionLabeller,
    CollectionParams,
    CollectionTrajectory,
    NavigationLabeller,
    NavigationParams,
    NavigationTrajectory,
    collection_targets,
    label_collection,
    label_navigation,
    navigation_rule_masks,
)

__all__ = [
    "COLLECTION_INTENTS",
    "DEFENSE_INTENTS",
    "FEATURE_NAMES",
    "FORMAT_VERSION",
    "NAVIGATION_INTENTS",
    "NO_LABEL",
    "CheckResult",
    "CollectionLabeller",
    "CollectionParams",
    "CollectionTrajectory",
    "DefenseClusterLabeller",
    "DefenseOnlineLabeller",
    "DefenseParams",
    "DefenseTrajectory",
    "LabellerFileError",
    "NavigationLabeller",
    "NavigationParams",
    "NavigationTrajectory",
    "auto_check_collection",
    "auto_check_defense",
    "auto_check_navigation",
    "collection_targets",
    "defense_features",
    "dtw_distances",
    "label_collection",
    "label_navigation",
    "name_windows",
    "navigation_rule_masks",
    "sliding_windows",
    "trajectory_features",
]
