"""Non-dominance and the exact two-objective hypervolume (both objectives minimised).

The hypervolume of a point set P against a reference point r is the area of the region
dominated by P and bounded by r: the union of the rectangles [F1_i, r1] x [F2_i, r2].
In two dimensions it is exact by one sort: walk the non-dominated points by increasing F1
(so decreasing F2) and add the strip each one adds below the previous F2.
"""

from __future__ import annotations

import numpy as np


def non_dominated(F: np.ndarray) -> np.ndarray:
    """Boolean mask of the rows of ``F`` (N, 2) that no other row dominates (minimising).

    Duplicates keep their first occurrence only.
    """
    F = np.asarray(F, float)
    n = F.shape[0]
    if n == 0:
        return np.zeros(0, bool)
    order = np.lexsort((F[:, 1], F[:, 0]))  # by F1, then F2
    keep = np.zeros(n, bool)
    best_f2 = np.inf
    for i in order:
        if F[i, 1] < best_f2:
            keep[i] = True
            best_f2 = F[i, 1]
    return keep


def hypervolume_2d(F: np.ndarray, reference: np.ndarray) -> float:
    """Exact hypervolume of the point set ``F`` (N, 2) against ``reference`` (2,).

    Points that do not strictly dominate the reference add nothing. NaN rows are ignored.
    """
    F = np.asarray(F, float).reshape(-1, 2)
    r = np.asarray(reference, float).reshape(2)
    F = F[np.all(np.isfinite(F), axis=1)]
    F = F[np.all(F < r, axis=1)]
    if F.shape[0] == 0:
        return 0.0
    F = F[non_dominated(F)]
    F = F[np.argsort(F[:, 0])]
    volume, previous_f2 = 0.0, r[1]
    for f1, f2 in F:
        volume += (r[0] - f1) * (previous_f2 - f2)
        previous_f2 = f2
    return float(volume)


def reference_point(F_exact: np.ndarray, margin: float = 0.1) -> np.ndarray:
    """Nadir of the exact front moved out by ``margin`` of its range in each objective.

    Taken from the exact front only, so it is the same for every method compared and no
    method's own output moves it; the margin lets the two extreme points of a front count
    (at the nadir itself they would add zero area).
    """
    F = np.asarray(F_exact, float).reshape(-1, 2)
    F = F[non_dominated(F)]
    ideal, nadir = F.min(axis=0), F.max(axis=0)
    span = np.where(nadir > ideal, nadir - ideal, np.maximum(np.abs(nadir), 1.0))
    return nadir + margin * span


def hypervolume_continuous(F: np.ndarray, reference: np.ndarray) -> float:
    """Hypervolume of the continuous front through the points ``F`` (N, 2).

    The front between neighbouring points is taken as the straight segment joining them
    (the trapezoid rule), so for a smooth front sampled at N points the error is
    O(1/N^2), against O(1/N) for :func:`hypervolume_2d` of the same points, which counts
    only the staircase they dominate. This is the reference for a sampled exact front.
    Points beyond the reference are left out (not clipped): put the reference beyond the
    front's nadir, as :func:`reference_point` does.
    """
    F = np.asarray(F, float).reshape(-1, 2)
    r = np.asarray(reference, float).reshape(2)
    F = F[np.all(np.isfinite(F), axis=1)]
    F = F[np.all(F <= r, axis=1)]  # a point on the box's edge still bounds a segment
    if F.shape[0] == 0:
        return 0.0
    F = F[non_dominated(F)]
    F = F[np.argsort(F[:, 0])]
    heights = r[1] - F[:, 1]
    strips = 0.5 * (heights[1:] + heights[:-1]) * np.diff(F[:, 0])
    return float(strips.sum() + (r[0] - F[-1, 0]) * heights[-1])
