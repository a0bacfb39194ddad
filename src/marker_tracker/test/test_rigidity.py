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
