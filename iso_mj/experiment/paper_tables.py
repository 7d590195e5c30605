"""The paper's reported results that our reports print beside our own measurements.

These are claims to test on our worlds, never targets: a report shows them in their own
column, labelled as the paper's, and nothing in the project tunes towards them.

``TABLE7``: Table 7, "Algorithm Overall Performance Comparison", per world and learner,
(mean, spread) of TSR (%), ACR and CE (%). The table's note says the spread is the
standard deviation over 10 runs; the text above it says 5 runs with a 95% interval. We
keep the numbers as printed and call the spread "±" in reports.
"""

from __future__ import annotations

__all__ = ["TABLE7", "TABLE7_NOTE", "table7_row"]

TABLE7_NOTE = "paper Table 7 (mean ± spread as printed; the paper's own worlds, not ours)"

_Metric = tuple[float, float]  # (mean, spread)

# world -> learner -> {"tsr": (%), "acr": ..., "ce": (%)}
TABLE7: dict[str, dict[str, dict[str, _Metric]]] = {
    "navigation": {
        "qmix": {"tsr": (72.3, 2.1), "acr": (145.2, 8.3), "ce": (23.4, 3.2)},
        "maddpg": {"tsr": (75.8, 1.9), "acr": (152.6, 7.1), "ce": (28.1, 2.8)},
        "coma": {"tsr": (78.1, 2.3), "acr": (158.9, 6.8), "ce": (31.7, 3.1)},
        "qtran": {"tsr": (76.4, 2.0), "acr": (149.8, 7.5), "ce": (26.9, 2.9)},
        "mappo": {"tsr": (81.2, 1.7), "acr": (165.4, 5.9), "ce": (35.2, 2.4)},
        "mat": {"tsr": (83.5, 1.6), "acr": (172.8, 5.4), "ce": (38.6, 2.2)},
        "roma": {"tsr": (82.1, 1.8), "acr": (168.3, 5.7), "ce": (36.4, 2.5)},
        "iso_magcg": {"tsr": (89.6, 1.4), "acr": (187.3, 4.2), "ce": (47.8, 1.9)},
    },
    "collection": {
        "qmix": {"tsr": (68.5, 2.8), "acr": (89.7, 5.1), "ce": (18.7, 2.9)},
        "maddpg": {"tsr": (71.2, 2.3), "acr": (95.3, 4.8), "ce": (22.4, 2.1)},
        "coma": {"tsr": (73.6, 2.6), "acr": (98.1, 4.2), "ce": (25.8, 2.7)},
        "qtran": {"tsr": (70.9, 2.4), "acr": (92.6, 4.9), "ce": (20.3, 2.5)},
        "mappo": {"tsr": (76.8, 2.1), "acr": (103.2, 3.8), "ce": (29.6, 2.3)},
        "mat": {"tsr": (79.1, 1.9), "acr": (108.5, 3.5), "ce": (33.2, 2.1)},
        "roma": {"tsr": (77.5, 2.0), "acr": (105.1, 3.9), "ce": (31.1, 2.4)},
        "iso_magcg": {"tsr": (84.2, 1.8), "acr": (125.6, 3.1), "ce": (42.3, 2.0)},
    },
    "defense": {
        "qmix": {"tsr": (65.8, 3.1), "acr": (112.4, 6.7), "ce": (21.2, 3.5)},
        "maddpg": {"tsr": (69.4, 2.7), "acr": (118.9, 5.9), "ce": (25.3, 2.8)},
        "coma": {"tsr": (71.7, 2.9), "acr": (125.3, 6.2), "ce": (28.6, 3.2)},
        "qtran": {"tsr": (68.2, 3.0), "acr": (115.7, 6.4), "ce": (23.1, 2.9)},
        "mappo": {"tsr": (74.5, 2.5), "acr": (131.8, 5.1), "ce": (32.4, 2.6)},
        "mat": {"tsr": (76.8, 2.3), "acr": (138.4, 4.8), "ce": (35.7, 2.4)},
        "roma": {"tsr": (75.2, 2.6), "acr": (134.2, 5.3), "ce": (33.8, 2.7)},
        "iso_magcg": {"tsr": (82.1, 2.0), "acr": (156.2, 4.6), "ce": (45.1, 2.2)},
    },
}


def table7_row(world: str, learner: str) -> dict[str, _Metric] | None:
    """The paper's Table 7 figures for a learner on one of its three worlds, or None where
    the paper has none: IPPO and the other learners it did not run, other worlds, and presets
    (``collection-easy`` is not the paper's scenario)."""
    return TABLE7.get(world, {}).get(learner)  # a preset's name is not a key: no paper column
