"""Rigid-group check: learned distances, the culprit of a broken group."""

import numpy as np

from marker_tracker.rigidity import RigidGroups

TRIANGLE = np.array([[0.0, 0.0, 1.0], [0.15, 0.0, 1.0], [0.15, 0.05, 1.02], [0.5, 0.5, 1.5]])


def test_a_marker_on_the_wrong_body_point_is_the_one_refused():
    groups = RigidGroups([np.array([0, 1, 2])], tolerance_m=0.02)
    measured = np.ones(4, dtype=bool)
    groups.learn(TRIANGLE, measured)
    moved = TRIANGLE.copy()
    moved[:3] += [0.03, -0.01, 0.02]  # the whole segment moved: nothing to refuse
    assert groups.violators(moved, measured, TRIANGLE) == []
    swapped = moved.copy()
    swapped[0] = moved[2] + [0.005, 0.0, 0.0]  # marker 0 snapped next to marker 2
    assert groups.violators(swapped, measured, moved) == [0]


def test_two_markers_disagreeing_the_one_that_jumped_is_refused():
    groups = RigidGroups([np.array([0, 1])], tolerance_m=0.02)
    groups.learn(TRIANGLE, np.ones(4, dtype=bool))
    now = TRIANGLE.copy()
    now[1] = [0.3, 0.0, 1.0]  # marker 1 jumped 15 cm
    assert groups.violators(now, np.ones(4, dtype=bool), TRIANGLE) == [1]


def test_groups_are_learned_only_when_complete():
    groups = RigidGroups([np.array([0, 1, 2])])
    partial = np.array([True, True, False, True])
    groups.learn(TRIANGLE, partial)
    assert groups.reference[0] is None
    assert groups.violators(TRIANGLE + 1.0, partial, TRIANGLE) == []  # nothing learned yet


def test_deviation_of_an_estimate_from_the_learned_distances():
    groups = RigidGroups([np.array([0, 1, 2]), np.array([2, 3])], tolerance_m=0.02)
    groups.learn(TRIANGLE, np.ones(4, dtype=bool))
    measured = np.array([True, True, False, False])  # marker 2 hidden, its estimate checked
    assert groups.deviation(2, TRIANGLE[2], TRIANGLE, measured) == 0.0
    off = TRIANGLE[2] + [0.0, 0.03, 0.0]  # 3 cm further from marker 1, ~2.6 cm from marker 0
    expected = max(
        abs(np.linalg.norm(off - TRIANGLE[o]) - np.linalg.norm(TRIANGLE[2] - TRIANGLE[o]))
        for o in (0, 1)
    )
    assert groups.deviation(2, off, TRIANGLE, measured) == np.float64(expected)
    assert groups.deviation(3, off, TRIANGLE, measured) == 0.0  # its group has no measured marker


def test_a_marker_refused_in_one_group_is_no_witness_in_its_other_group():
    """Marker 2 is in both groups (as the lateral epicondyle is in the arm's and the
    forearm's): refused in the first, it is refused once and does not, in the second,
    make marker 3 (whose segment moved 15 cm, farther than marker 2's 10 cm jump) the
    culprit."""
    groups = RigidGroups([np.array([0, 1, 2]), np.array([2, 3])], tolerance_m=0.02)
    measured = np.ones(4, dtype=bool)
    groups.learn(TRIANGLE, measured)
    now = TRIANGLE.copy()
    now[3] += [0.15, 0.0, 0.0]  # the second segment moved 15 cm since the last frame
    now[2] = TRIANGLE[0] + [0.06, 0.0, 0.0]  # marker 2 snapped onto another point, 6 cm off
    assert groups.violators(now, measured, TRIANGLE) == [2]


def test_group_placements_find_the_group_among_other_blobs_best_first():
    """A triangle of markers among five blobs: the one placement that keeps every learned
    distance within the tolerance is found, whatever order the blobs come in; a blob a
    member may not take (another area) is never used; with every point moved by 4 mm the
    placement's error says so."""
    from marker_tracker.rigidity import group_placements

    rng = np.random.default_rng(3)
    group = np.array([[0.0, 0.0, 1.0], [0.05, 0.0, 1.0], [0.0, 0.12, 1.02]])
    reference = np.linalg.norm(group[:, None] - group[None], axis=2)
    others = np.array([[0.3, 0.3, 1.1], [-0.2, 0.1, 0.9]])
    points = np.vstack([others[:1], group[2], others[1:], group[0], group[1]])  # shuffled
    distances = np.linalg.norm(points[:, None] - points[None], axis=2)
    everywhere = [list(range(5))] * 3
    found = group_placements(reference, everywhere, distances, 0.02)
    assert found[0] == (0.0, (3, 4, 1))
    assert all(cost > 0.02 / 3 for cost, _ in found[1:])  # any other placement breaks some
    # member 0 may not take point 3 (it lies in another area): no full placement is left
    assert all(
        where[0] != 3
        for _, where in group_placements(
            reference, [[0, 1, 2, 4], *everywhere[1:]], distances, 0.02
        )
    )
    moved = points + rng.normal(0.0, 0.004, points.shape)
    noisy = group_placements(
        reference, everywhere, np.linalg.norm(moved[:, None] - moved[None], axis=2), 0.02
    )
    assert noisy[0][1] == (3, 4, 1) and 0.0 < noisy[0][0] < 0.02


# the arm's markers (acromion side, mid-arm, elbow) nearly on a line, 49 and 118 mm apart
LINE = np.array([[0.0, 0.0, 1.0], [0.049, 0.0, 1.0], [0.167, 0.0, 1.0], [0.4, 0.3, 1.2]])


# the forearm's markers: epicondyle, lateral forearm marker and radial styloid nearly on a
# line, the ulnar styloid 6.5 cm off it
FOREARM = np.array([[0.0, 0.0, 1.0], [0.114, 0.0, 1.0], [0.28, 0.0, 1.0], [0.27, 0.04, 1.05]])


def test_a_marker_on_its_neighbours_blob_is_refused_by_a_height_the_distances_miss():
    """The ulnar styloid on the radial styloid's blob (the radial one hidden): its distances
    to the epicondyle and the forearm marker change by 2-3 mm, well within the 2 cm
    tolerance, but the forearm marker's height over the line from the epicondyle to it
    (the robust height: over the triangle's longest side) falls from 2.6 cm to 0."""
    groups = RigidGroups([np.array([0, 1, 2, 3])], tolerance_m=0.02)
    groups.learn(FOREARM, np.ones(4, dtype=bool))
    now = FOREARM.copy()
    now[3] = FOREARM[2] + [0.001, -0.001, 0.0]
    measured = np.array([True, True, False, True])
    for o in (0, 1):
        change = np.linalg.norm(now[3] - now[o]) - np.linalg.norm(FOREARM[3] - FOREARM[o])
        assert abs(change) < 0.005  # the distances hold
    assert groups.violators(now, measured, FOREARM) == [3]
    now[3] = FOREARM[3] + [0.004, 0.006, -0.003]  # the marker itself, a few mm of noise
    assert groups.violators(now, measured, FOREARM) == []


def test_noise_on_a_short_side_is_no_reason_to_refuse():
    """On a line of markers (the arm's: 49 and 118 mm apart) 5 mm of lateral noise on the
    middle one tilts the short side's line by 6 degrees: the end marker's height over it
    moves by 1.7 cm, its height over the long side by 5 mm. Only the robust height is
    checked: nothing refused."""
    groups = RigidGroups([np.array([0, 1, 2])], tolerance_m=0.02)
    measured = np.ones(4, dtype=bool)
    groups.learn(LINE, measured)
    now = LINE.copy()
    now[1] += [0.0, 0.006, 0.0]
    now[2] += [0.0, -0.004, 0.0]
    assert groups.violators(now, measured, LINE) == []


def test_two_lone_markers_disagreeing_are_refused_both_unless_one_is_known():
    """Two markers of a group, nothing else measured in it, break their distance: with
    no recent position of either (back after an occlusion) nothing tells which one is
    wrong, and both are refused; when one keeps its distances in its other group, the
    other is; when both were accepted a frame ago, the one that moved farther is."""
    groups = RigidGroups([np.array([0, 1, 2]), np.array([2, 3])], tolerance_m=0.02)
    groups.learn(TRIANGLE, np.ones(4, dtype=bool))
    now = TRIANGLE.copy()
    now[3] = TRIANGLE[2] + [0.0, 0.1, 0.0]  # marker 3 on another blob, 10 cm off
    nothing_recent = np.full(4, 50)
    lone = np.array([False, False, True, True])
    assert sorted(groups.violators(now, lone, TRIANGLE, nothing_recent)) == [2, 3]
    # marker 2 keeps its distances to markers 0 and 1 of its other group
    assert groups.violators(now, np.ones(4, dtype=bool), TRIANGLE, nothing_recent) == [3]
    last = TRIANGLE.copy()
    last[2] -= [0.005, 0.0, 0.0]  # a frame ago: marker 2 moved 5 mm since, marker 3 10 cm
    assert groups.violators(now, lone, last, np.ones(4)) == [3]


def test_of_two_markers_that_swapped_blobs_the_one_left_alone_goes_too():
    """Markers 2 and 3 swap blobs: their mutual distance holds, 2 breaks its group with 0
    and 1 and is refused; 3 then has no witness left but 2, with which it agreed: it is
    as wrong, and given as an accomplice. With a witness of its own it is not."""
    groups = RigidGroups([np.array([0, 1, 2]), np.array([2, 3])], tolerance_m=0.02)
    measured = np.ones(4, dtype=bool)
    groups.learn(TRIANGLE, measured)
    now = TRIANGLE.copy()
    now[[2, 3]] = TRIANGLE[[3, 2]]
    refused = groups.violators(now, measured, TRIANGLE)
    assert refused == [2]
    assert groups.accomplices(refused, now, measured) == [3]
    assert groups.accomplices([], now, measured) == []
    witnessed = RigidGroups([np.array([0, 1, 2]), np.array([2, 3]), np.array([1, 3])], 0.02)
    witnessed.learn(TRIANGLE, measured)
    now[3] = TRIANGLE[3]  # marker 3 on its own blob, its distance to 1 holds
    assert witnessed.accomplices([2], now, measured) == []


def test_a_marker_coming_back_needs_two_witnesses():
    """One distance within 2 cm lets a neighbour's blob at about the same range pass:
    a marker back after an occlusion is confirmed by two measured markers of its groups
    (by the one other member of a pair group)."""
    groups = RigidGroups([np.array([0, 1, 2]), np.array([2, 3])], tolerance_m=0.02)
    groups.learn(TRIANGLE, np.ones(4, dtype=bool))
    assert groups.confirmed(0, np.array([True, True, False, False])) is False
    assert groups.confirmed(0, np.array([True, True, True, False])) is True
    assert groups.confirmed(3, np.array([False, False, True, True])) is True  # a pair
    assert groups.confirmed(2, np.array([False, False, True, True])) is False  # 3 alone
    assert groups.confirmed(2, np.array([False, True, True, True])) is True  # 1 and 3


def test_only_markers_off_a_line_have_a_shape_to_find_them_by():
    from marker_tracker.rigidity import has_shape, triangle_heights

    line = np.linalg.norm(LINE[:3, None] - LINE[None, :3], axis=2)
    assert not has_shape(line, [0, 1, 2], 0.02)
    spread = np.linalg.norm(TRIANGLE[:, None] - TRIANGLE[None], axis=2)
    assert has_shape(spread, [0, 1, 3], 0.02) and not has_shape(spread, [0, 1], 0.02)
    # heights against the triangle's area from its coordinates
    a, b, c = TRIANGLE[0], TRIANGLE[1], TRIANGLE[3]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a))
    heights = triangle_heights(spread, np.array([[0, 1, 3]]))[0]
    expected = [2 * area / np.linalg.norm(c - b), 2 * area / np.linalg.norm(a - c)]
    expected.append(2 * area / np.linalg.norm(b - a))
    np.testing.assert_allclose(heights, expected, rtol=1e-9)
