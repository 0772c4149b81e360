r"""The published numbers of the Gen2SM paper (WACV 2025), to print beside a run's: ``gen2sm report --paper-rows``.

Rotation accuracies in percent, copied from the paper's LaTeX:

* :data:`TABLE1` — Table 1: acc@15 and acc@30 on NAVI (27 objects) and GSO (23 objects), 20 pairs
  per object (E2VG's benchmark);
* :data:`TABLE2` — Table 2: acc@15 and acc@30 on GSO pairs with a viewpoint change δ ≥ 120° and
  δ ≥ 150° (δ is not defined in the paper; :mod:`gen2sm.eval.protocol`).

Every row is labelled as published wherever it is printed; nothing here was measured by gen2sm.
"""

from __future__ import annotations

__all__ = ["TABLE1", "TABLE2", "PAPER"]

#: the source of the numbers
PAPER = "Gen2SM, WACV 2025 (published)"

#: Table 1: method -> {"navi": (acc@15, acc@30), "gso": (acc@15, acc@30)}, percent
TABLE1: dict[str, dict[str, tuple[float, float]]] = {
    "SIFT+ZoeDepth+PnP": {"navi": (19.66, 25.55), "gso": (7.17, 13.04)},
    "SIFT+ZoeDepth+Procrustes": {"navi": (16.65, 26.72), "gso": (5.00, 14.78)},
    "RPR": {"navi": (17.23, 33.99), "gso": (4.57, 15.87)},
    "LoFTR": {"navi": (16.59, 27.99), "gso": (20.65, 29.57)},
    "3DAHV": {"navi": (28.23, 48.34), "gso": (16.74, 38.91)},
    "ID-Pose": {"navi": (10.09, 36.66), "gso": (20.43, 40.43)},
    "RelPose++": {"navi": (24.33, 40.05), "gso": (15.65, 32.17)},
    "E2VG (N=64)": {"navi": (42.69, 64.21), "gso": (39.30, 55.86)},
    "E2VG (N=128)": {"navi": (43.16, 66.47), "gso": (40.43, 57.61)},
    "Gen2SM": {"navi": (55.32, 82.14), "gso": (58.26, 72.61)},
}

#: Table 2 (GSO): method -> {"120": (acc@15, acc@30) at δ ≥ 120°, "150": (...) at δ ≥ 150°}, percent
TABLE2: dict[str, dict[str, tuple[float, float]]] = {
    "RelPose++": {"120": (4.07, 17.89), "150": (3.64, 16.62)},
    "3DAHV": {"120": (13.82, 21.38), "150": (14.55, 20.00)},
    "ID-Pose": {"120": (6.05, 21.14), "150": (9.09, 20.00)},
    "E2VG": {"120": (19.51, 34.14), "150": (16.36, 32.73)},
    "Gen2SM": {"120": (31.71, 49.59), "150": (21.82, 47.27)},
}
