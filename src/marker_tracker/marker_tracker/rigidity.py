"""Rigid-group check in 3D: markers on one segment keep their mutual distances.

A label swap or a snap onto another marker's blob moves a marker onto the
wrong body point; in 3D that breaks the distances to the other markers of its
segment. `RigidGroups(groups, tolerance_m)` learns each group's pairwise
distances from the first frame where all its markers are measured, then
`violators(positions_m, measured, last_m)` returns the markers to refuse this
frame: repeatedly the marker breaking the most distances (by more than the
tolerance) among the measured ones of its group; when two measured markers
only disagree with each other, the one that jumped farther from its last
accepted position; a marker refused in one group (a marker may be in two) no longer
counts as measured in the others. `confirmed(i, measured)`: whether a marker has another
measured marker in one of its learned groups (what a marker coming back
after an occlusion needs before it is believed). `deviation(i, point_m,
positions_m, measured)`: how far (m) a candidate position of marker i breaks its
learned distances to the measured markers (what an estimate of a hidden marker
must keep). Positions in metres, camera frame; NaN = not measured.
"""

from __future__ import annotations

import itertools

import numpy as np


class RigidGroups:
    """Pairwise-distance memory and check of marker groups (indices into the marker list)."""

    def __init__(self, groups: list[np.ndarray], tolerance_m: float = 0.03) -> None:
        self.groups = [np.asarray(g, dtype=int) for g in groups if len(g) >= 2]
        self.tolerance_m = tolerance_m
        self.reference: list[np.ndarray | None] = [None] * len(self.groups)

    def learn(self, positions_m: np.ndarray, measured: np.ndarray) -> None:
        """Store the distances of every group not learned yet whose markers are all measured."""
        for k, group in enumerate(self.groups):
            if self.reference[k] is None and measured[group].all():
                p = positions_m[group]
                self.reference[k] = np.linalg.norm(p[:, None] - p[None, :], axis=2)

    def violators(
        self, positions_m: np.ndarray, measured: np.ndarray, last_m: np.ndarray
    ) -> list[int]:
        """Indices of measured markers inconsistent with their group (see module doc)."""
        refused: list[int] = []
        for k, group in enumerate(self.groups):
            reference = self.reference[k]
            if reference is None:
                continue
            # a marker refused in one group (the epicondyle is in two) is no witness here
            active = [
                a for a in range(len(group)) if measured[group[a]] and int(group[a]) not in refused
            ]
            while len(active) >= 2:
                broken = {a: 0 for a in active}
                for a, b in itertools.combinations(active, 2):
                    d = np.linalg.norm(positions_m[group[a]] - positions_m[group[b]])
                    if abs(d - reference[a, b]) > self.tolerance_m:
                        broken[a] += 1
                        broken[b] += 1
                worst = max(broken.values())
                if worst == 0:
                    break
                candidates = [a for a in active if broken[a] == worst]
                jumps = [
                    np.linalg.norm(positions_m[group[a]] - last_m[group[a]]) for a in candidates
                ]
                jumps = [j if np.isfinite(j) else np.inf for j in jumps]
                culprit = candidates[int(np.argmax(jumps))]
                refused.append(int(group[culprit]))
                active.remove(culprit)
        return refused

    def confirmed(self, index: int, measured: np.ndarray) -> bool | None:
        """True when another measured marker shares a learned group with `index` (its
        distances were just checked by `violators`), False when none does, None when
        `index` is in no learned group (nothing to check it against)."""
        groups = [
            g
            for g, ref in zip(self.groups, self.reference, strict=True)
            if ref is not None and index in g
        ]
        if not groups:
            return None
        return any(measured[m] for g in groups for m in g if m != index)

    def deviation(
        self, index: int, point_m: np.ndarray, positions_m: np.ndarray, measured: np.ndarray
    ) -> float:
        """Largest |distance - learned distance| (m) from `point_m`, a position of marker
        `index`, to the measured markers of its learned groups (0 without any)."""
        worst = 0.0
        for group, reference in zip(self.groups, self.reference, strict=True):
            if reference is None or index not in group:
                continue
            b = int(np.flatnonzero(group == index)[0])
            others = [o for o in range(len(group)) if o != b and measured[group[o]]]
            if others:
                distances = np.linalg.norm(positions_m[group[others]] - point_m, axis=1)
                worst = max(worst, float(np.abs(distances - reference[b, others]).max()))
        return worst


def group_placements(
    reference: np.ndarray,
    choices: list[list[int]],
    distances_m: np.ndarray,
    tolerance_m: float,
) -> list[tuple[float, tuple[int, ...]]]:
    """Every placement of a whole group on distinct points that keeps each learned distance
    within the tolerance, best first: (RMS distance error in m, the point of each member).

    reference (k, k): the group's learned distances (m); choices[b]: the points member b
    may take (its area's blobs); distances_m (n, n): between the points. A depth-first
    search that drops a branch at the first broken distance: a few hundred leaves at most
    for four members on a dozen blobs.
    """
    k = len(choices)
    found: list[tuple[float, tuple[int, ...]]] = []
    chosen: list[int] = []

    def extend(b: int, squared: float) -> None:
        if b == k:
            pairs = k * (k - 1) / 2
            found.append((float(np.sqrt(squared / pairs)), tuple(chosen)))
            return
        for point in choices[b]:
            if point in chosen:
                continue
            errors = [abs(distances_m[point, chosen[o]] - reference[b, o]) for o in range(b)]
            if errors and max(errors) > tolerance_m:
                continue
            chosen.append(point)
            extend(b + 1, squared + sum(e * e for e in errors))
            chosen.pop()

    extend(0, 0.0)
    return sorted(found)
