"""Rigid-group check in 3D: markers on one segment keep their mutual distances.

A label swap or a snap onto another marker's blob moves a marker onto the
wrong body point; in 3D that breaks the distances to the other markers of its
segment. `RigidGroups(groups, tolerance_m)` learns each group's pairwise
distances from the first frame where all its markers are measured, then
`violators(positions_m, measured, last_m)` returns the markers to refuse this
frame: per group, the measured members outside its largest subset whose
distances and triangle heights all hold within the tolerance (ties: the
smallest distance errors, then those most constraints of all their groups
confirm, then the slowest since their last accepted positions, else only what
the tied subsets share is kept); a marker refused in one group (a marker may be
in two) no longer counts as measured in the others.
`confirmed(i, measured, steady)`: whether a marker coming back after an
occlusion has witnesses in its learned groups (one marker tracked all along, or
two measured ones) to be believed. `deviation(i, point_m, positions_m, measured)`: how far
(m) a candidate position of marker i breaks its learned distances to the
measured markers (what an estimate of a hidden marker must keep).
`shape_kept`: the heights of a marker's triangles, what the distances miss of a
group nearly on a line. Positions in metres, camera frame; NaN = not measured.
"""

from __future__ import annotations

import itertools

import numpy as np

# a last accepted position older than this (frames) says nothing of a marker's speed
RECENT_FRAMES = 3
# a triangle's robust height (its apex over its longest side) is a sideways offset, with
# less of the depth noise a distance carries: on correctly detected markers it stays
# within 8 mm of the learned one in 99.9 % of triangles, 14.5 mm at most (6437 triangles
# of three sessions with dropped frames, docs/tracker.md); held to this share of the
# distance tolerance
HEIGHT_TOLERANCE_SHARE = 0.75


class RigidGroups:
    """Pairwise-distance memory and check of marker groups (indices into the marker list)."""

    def __init__(self, groups: list[np.ndarray], tolerance_m: float = 0.03) -> None:
        self.groups = [np.asarray(g, dtype=int) for g in groups if len(g) >= 2]
        self.tolerance_m = tolerance_m
        self.reference: list[np.ndarray | None] = [None] * len(self.groups)
        # per group: its pairs (p, 2) and triangles (t, 3) of member indices
        self._pairs = [_combinations(len(g), 2) for g in self.groups]
        self._triangles = [_combinations(len(g), 3) for g in self.groups]
        # per group: where a pair or triangle of members (ascending) is in those lists
        self._pair_index = [{tuple(x): i for i, x in enumerate(p.tolist())} for p in self._pairs]
        self._triangle_index = [
            {tuple(x): i for i, x in enumerate(t.tolist())} for t in self._triangles
        ]
        self._flat: _FlatChecks | None = None  # the learned groups' checks, all at once

    def learn(self, positions_m: np.ndarray, measured: np.ndarray) -> None:
        """Store the distances of every group not learned yet whose markers are all measured."""
        learned = False
        for k, group in enumerate(self.groups):
            if self.reference[k] is None and measured[group].all():
                p = positions_m[group]
                self.reference[k] = np.linalg.norm(p[:, None] - p[None, :], axis=2)
                learned = True
        if learned:
            self._flat = _FlatChecks(self)

    def violators(
        self,
        positions_m: np.ndarray,
        measured: np.ndarray,
        last_m: np.ndarray,
        last_age: np.ndarray | None = None,
    ) -> list[int]:
        """Indices of measured markers inconsistent with their group (module doc).

        Per group, its largest subset of measured members whose distances and triangle
        heights all hold is kept, the others refused. Of equally large subsets: the one
        with the smallest sum of distance errors, then the one whose markers more
        constraints of all their groups confirm, then the one whose markers moved
        slowest since their last accepted positions last_m (n, 3), `last_age` (n,)
        frames ago (1 when not given; older than RECENT_FRAMES: unknown). Subsets still
        tied (two lone markers disagreeing, nothing else known) keep only what they
        share: a guess would be a coin toss.
        """
        refused: list[int] = []
        checks = self._checks(positions_m, measured)
        if not any(p.any() or t.any() for p, t, _ in checks.values()):
            return refused
        support = np.zeros(len(positions_m), dtype=int)
        for k, (pair_broken, triangle_broken, _) in checks.items():
            holding = self._counts(k, ~pair_broken, ~triangle_broken, measured[self.groups[k]])
            np.add.at(support, self.groups[k], holding)
        age = np.ones(len(positions_m)) if last_age is None else np.maximum(last_age, 1)
        speed = np.linalg.norm(positions_m - last_m, axis=1) / age
        speed[~np.isfinite(speed) | (age > RECENT_FRAMES)] = np.inf
        for k, check in checks.items():
            group = self.groups[k]
            # a marker refused in one group (the epicondyle is in two) is no witness here
            active = np.flatnonzero(measured[group] & ~np.isin(group, refused))
            kept = self._largest_consistent(k, active, check, speed[group], support[group])
            refused.extend(int(group[a]) for a in active if a not in kept)
        return refused

    def _largest_consistent(
        self,
        k: int,
        active: np.ndarray,
        check: tuple[np.ndarray, np.ndarray, np.ndarray],
        speed: np.ndarray,
        support: np.ndarray,
    ) -> set[int]:
        """The members of group k to keep (see `violators`); speed and support per member."""
        pair_broken, triangle_broken, pair_error = check
        pair_index, triangle_index = self._pair_index[k], self._triangle_index[k]
        for size in range(len(active), 0, -1):
            options = []
            for subset in itertools.combinations(active.tolist(), size):
                pairs = [pair_index[p] for p in itertools.combinations(subset, 2)]
                triangles = [triangle_index[t] for t in itertools.combinations(subset, 3)]
                if pair_broken[pairs].any() or triangle_broken[triangles].any():
                    continue
                members = list(subset)
                key = (
                    round(float(pair_error[pairs].sum()), 4),  # to 0.1 mm
                    -int(support[members].sum()),
                    float(speed[members].max()),
                )
                options.append((key, set(subset)))
            if options:
                best = min(key for key, _ in options)
                return set.intersection(*(kept for key, kept in options if key == best))
        return set()

    def _checks(
        self, positions_m: np.ndarray, measured: np.ndarray
    ) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Per learned group: which of its pairs of measured markers break their
        distance, which of its triangles of measured markers break their robust height
        (over the longest side, learned), and each pair's |distance error| (m)."""
        flat = self._flat
        if flat is None:
            return {}
        with np.errstate(invalid="ignore", divide="ignore"):
            p = positions_m
            error = np.abs(np.linalg.norm(p[flat.i] - p[flat.j], axis=1) - flat.distance)
            pair_broken = (error > self.tolerance_m) & measured[flat.i] & measured[flat.j]
            base = p[flat.c] - p[flat.b]
            cross = np.cross(p[flat.b] - p[flat.apex], p[flat.c] - p[flat.apex])
            height = np.linalg.norm(cross, axis=1) / np.linalg.norm(base, axis=1)
            off = np.abs(height - flat.height) > HEIGHT_TOLERANCE_SHARE * self.tolerance_m
            triangle_broken = off & measured[flat.apex] & measured[flat.b] & measured[flat.c]
        return {
            k: (pair_broken[ps], triangle_broken[ts], error[ps])
            for k, ps, ts in zip(flat.groups, flat.pair_slices, flat.triangle_slices, strict=True)
        }

    def _counts(
        self, k: int, pairs: np.ndarray, triangles: np.ndarray, active: np.ndarray
    ) -> np.ndarray:
        """Per member of group k, how many of the flagged pairs and triangles among active
        members it is in."""
        n = len(self.groups[k])
        pair_members = self._pairs[k][pairs & active[self._pairs[k]].all(axis=1)]
        triangle_members = self._triangles[k][triangles & active[self._triangles[k]].all(axis=1)]
        return np.bincount(pair_members.ravel(), minlength=n) + np.bincount(
            triangle_members.ravel(), minlength=n
        )

    def accomplices(
        self, refused: list[int], positions_m: np.ndarray, measured: np.ndarray
    ) -> list[int]:
        """Measured markers, not refused, that keep their learned distance to a refused
        one and have no other measured witness: two markers that swapped blobs keep
        their mutual distance, so the one left alone in its group is as wrong."""
        out: list[int] = []
        if not refused:
            return out
        kept = measured.copy()
        kept[refused] = False
        for i in np.flatnonzero(kept):
            agreed, witnessed = False, False
            for group, reference in zip(self.groups, self.reference, strict=True):
                if reference is None or i not in group:
                    continue
                b = int(np.flatnonzero(group == i)[0])
                for o, m in enumerate(group):
                    if o == b or not measured[m]:
                        continue
                    if kept[m]:
                        witnessed = True
                    elif m in refused:
                        d = np.linalg.norm(positions_m[i] - positions_m[m])
                        agreed |= bool(abs(d - reference[b, o]) <= self.tolerance_m)
            if agreed and not witnessed:
                out.append(int(i))
        return out

    def confirmed(
        self, index: int, measured: np.ndarray, steady: np.ndarray | None = None
    ) -> bool | None:
        """True when a marker back after an occlusion has witnesses among the measured
        markers of its learned groups (its distances to them were just checked by
        `violators`): one `steady` marker (tracked all along, not back itself), else
        two (one distance alone lets a neighbour's blob at about the same range pass;
        two markers back at once may be each other's only witness on a neighbour pair),
        or the one other member of a pair group; False when it has fewer; None when
        `index` is in no learned group (nothing to check it against)."""
        groups = [
            g
            for g, ref in zip(self.groups, self.reference, strict=True)
            if ref is not None and index in g
        ]
        if not groups:
            return None
        others = sorted({int(m) for g in groups for m in g} - {index})
        if steady is not None and steady[others].any():
            return True
        return int(measured[others].sum()) >= min(2, len(others))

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


class _FlatChecks:
    """The learned groups' pairs and triangles as flat arrays of marker indices, to check
    them all with a few array operations per frame: pairs (i, j) with their learned
    distance, triangles (apex, b, c) — the apex the vertex facing the longest learned
    side b-c — with the apex's learned height over it (m); per group its slices."""

    def __init__(self, rigid: RigidGroups) -> None:
        self.groups: list[int] = []
        self.pair_slices: list[slice] = []
        self.triangle_slices: list[slice] = []
        i, j, distance, apex, b, c, height = [], [], [], [], [], [], []
        for k, group in enumerate(rigid.groups):
            reference = rigid.reference[k]
            if reference is None:
                continue
            self.groups.append(k)
            pairs, triangles = rigid._pairs[k], rigid._triangles[k]
            self.pair_slices.append(slice(len(i), len(i) + len(pairs)))
            i.extend(group[pairs[:, 0]])
            j.extend(group[pairs[:, 1]])
            distance.extend(reference[pairs[:, 0], pairs[:, 1]])
            self.triangle_slices.append(slice(len(apex), len(apex) + len(triangles)))
            heights = triangle_heights(reference, triangles)
            for t, members in enumerate(triangles):
                x, y, z = members
                facing = [reference[y, z], reference[z, x], reference[x, y]]
                top = int(np.argmax(facing))  # the vertex facing the longest side
                apex.append(group[members[top]])
                b.append(group[members[(top + 1) % 3]])
                c.append(group[members[(top + 2) % 3]])
                height.append(heights[t, top])
        self.i, self.j = np.array(i, dtype=int), np.array(j, dtype=int)
        self.distance = np.array(distance, dtype=float)
        self.apex, self.b, self.c = (np.array(v, dtype=int) for v in (apex, b, c))
        self.height = np.array(height, dtype=float)


def _combinations(n: int, r: int) -> np.ndarray:
    """The r-member subsets of range(n), (c, r) int."""
    return np.array(list(itertools.combinations(range(n), r)), dtype=int).reshape(-1, r)


def triangle_heights(distances_m: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Heights (t, 3) m of triangles (t, 3) of point indices, from the points' distances
    (n, n): column j the height of vertex j over the opposite side (Heron's formula; 0
    for a degenerate triangle, NaN where a distance is)."""
    a, b, c = triangles.T
    side_bc, side_ca, side_ab = distances_m[b, c], distances_m[c, a], distances_m[a, b]
    s = 0.5 * (side_bc + side_ca + side_ab)
    area = np.sqrt(np.maximum(s * (s - side_bc) * (s - side_ca) * (s - side_ab), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        return 2.0 * area[:, None] / np.stack([side_bc, side_ca, side_ab], axis=1)


def shape_kept(
    reference: np.ndarray,
    distances_m: np.ndarray,
    member: int,
    anchors: list[int],
    tolerance_m: float,
) -> bool:
    """Whether `member`'s height over the line through each pair of its `anchors` is its
    learned one within the tolerance (indices into the group; both matrices (k, k), m).

    The distances alone are loose where a group's markers stand nearly on a line (the
    deltoid, lateral arm and epicondyle markers): a point off the line by `h` changes its
    distances only by about h^2 / (2 d), so a neighbour's blob 7 cm to the side keeps a
    2 cm tolerance. Every height is held, also over a short side, where the anchors'
    noise tilts the line: stricter than `violators`, for a blob taken on geometry alone.
    """
    pairs = list(itertools.combinations(anchors, 2))
    if not pairs:
        return True
    triangles = np.array([(member, o1, o2) for o1, o2 in pairs], dtype=int)
    height = triangle_heights(distances_m, triangles)[:, 0]
    learned = triangle_heights(reference, triangles)[:, 0]
    return bool((np.abs(height - learned) <= tolerance_m).all())


def has_shape(reference: np.ndarray, members: list[int], tolerance_m: float) -> bool:
    """Whether some three of `members` (indices into the group) stand, by the learned
    distances (k, k) m, on a triangle none of whose heights is within the tolerance: a
    shape to recognise. Markers nearly on a line (the arm's) match any row of blobs
    with about their spacing, found again from nothing."""
    triangles = np.array(list(itertools.combinations(members, 3)), dtype=int).reshape(-1, 3)
    heights = triangle_heights(reference, triangles)
    return bool((heights.min(axis=1, initial=np.inf) > tolerance_m).any())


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
