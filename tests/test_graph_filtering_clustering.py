"""Tests of vessel4d.graph primitive filtering and two-stage clustering.

Thresholds are checked on hand cases (values exactly at the thresholds are kept);
clustering is compared with scikit-learn's DBSCAN / KMeans used directly.
"""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.cluster import DBSCAN

from vessel4d.graph import (
    cluster_primitives,
    dbscan_within_groups,
    filter_primitives,
    kmeans_color_groups,
)

RED = (0.9, 0.1, 0.1)
BLUE = (0.1, 0.2, 0.9)


# ---------------------------------------------------------------------- helpers


def canonical(labels) -> list[int]:
    """Relabel clusters 0..K-1 by lowest member index (noise stays -1)."""
    mapping, out = {}, []
    for lab in labels:
        lab = int(lab)
        if lab < 0:
            out.append(-1)
            continue
        if lab not in mapping:
            mapping[lab] = len(mapping)
        out.append(mapping[lab])
    return out


def partition(labels) -> set[frozenset[int]]:
    groups: dict[int, set[int]] = {}
    for n, lab in enumerate(labels):
        if lab >= 0:
            groups.setdefault(int(lab), set()).add(n)
    return {frozenset(g) for g in groups.values()}


def blob(rng, center, n, spread=0.15):
    return np.asarray(center, float) + rng.uniform(-spread, spread, size=(n, 3))


# ------------------------------------------------------------- filter_primitives


def test_thresholds_inclusive_hand_cases():
    # population std of (0.5, 0.5 + d, 0.5 - d) is d * sqrt(2/3)
    d = 0.05 / np.sqrt(2.0 / 3.0)
    scales = np.array([
        [0.07, 0.01, 0.01],   # max exactly at the radius threshold -> keep
        [0.01, 0.02, 0.069],  # max below -> drop
        [0.2, 0.2, 0.2],
        [0.2, 0.2, 0.2],
        [0.2, 0.2, 0.2],
        [0.2, 0.2, 0.2],
    ])
    opacity = np.array([0.5, 0.5, 0.05, 0.0499, 0.5, 0.5])
    colors = np.array([
        RED, RED, RED, RED,
        (0.0, 0.0, 0.15),  # std = 0.15 * sqrt(2)/3 = 0.0707 -> keep
        (0.5, 0.5, 0.5),   # grey: std 0 -> drop
    ])
    keep = filter_primitives(scales, opacity, colors)
    assert keep.dtype == bool and keep.shape == (6,)
    assert keep.tolist() == [True, False, True, False, True, False]
    # colour std exactly at the threshold (up to rounding): use a threshold a hair
    # below/above the computed population std
    c = np.array([[0.5, 0.5 + d, 0.5 - d]])
    std = float(np.std(c))
    assert std == pytest.approx(0.05, rel=1e-12)
    assert filter_primitives(None, None, c, min_rgb_std=std).tolist() == [True]
    assert filter_primitives(None, None, c, min_rgb_std=std * (1 + 1e-9)).tolist() == [False]


def test_colour_std_is_population_std():
    # (0, 0, 0.1): population std 0.04714 (< 0.05), sample std 0.05774 (> 0.05)
    c = np.array([[0.0, 0.0, 0.1]])
    assert filter_primitives(None, None, c).tolist() == [False]
    c = np.array([[0.0, 0.0, 0.11]])  # population std 0.05185
    assert filter_primitives(None, None, c).tolist() == [True]


def test_exact_threshold_values_kept():
    assert filter_primitives(np.array([[0.07, 0.07, 0.07]]), None, None).tolist() == [True]
    assert filter_primitives(None, np.array([0.05]), None).tolist() == [True]
    assert filter_primitives(np.array([[0.5, 0.5, 0.5]]), None, None,
                             min_radius_mm=0.5).tolist() == [True]
    assert filter_primitives(None, np.array([0.3]), None, min_opacity=0.3).tolist() == [True]


def test_matches_brute_force_random():
    rng = np.random.default_rng(0)
    N = 200
    scales = rng.uniform(0, 0.15, size=(N, 3))
    opacity = rng.uniform(0, 0.1, size=N)
    colors = rng.uniform(0, 0.2, size=(N, 3))
    expected = []
    for n in range(N):
        m = sum(colors[n]) / 3
        std = np.sqrt(sum((c - m) ** 2 for c in colors[n]) / 3)
        expected.append(max(scales[n]) >= 0.07 and opacity[n] >= 0.05 and std >= 0.05)
    got = filter_primitives(scales, opacity, colors)
    assert got.tolist() == expected
    assert 0 < sum(expected) < N


def test_none_skips_criterion():
    scales = np.array([[0.01, 0.01, 0.01], [0.2, 0.2, 0.2]])
    opacity = np.array([0.9, 0.01])
    colors = np.array([(0.5, 0.5, 0.5), RED])
    assert filter_primitives(scales, None, None).tolist() == [False, True]
    assert filter_primitives(None, opacity, None).tolist() == [True, False]
    assert filter_primitives(None, None, colors).tolist() == [False, True]
    assert filter_primitives(None, opacity, colors).tolist() == [False, False]
    assert filter_primitives(scales, None, colors).tolist() == [False, True]
    with pytest.raises(ValueError):
        filter_primitives(None, None, None)


def test_per_frame_inputs_give_t_by_n():
    T, N = 3, 4
    scales = np.full((T, N, 3), 0.2)
    scales[1, 2] = 0.01  # too small in frame 1 only
    opacity = np.full((T, N), 0.9)
    opacity[2, 0] = 0.0  # transparent in frame 2 only
    colors = np.array([RED, BLUE, RED, (0.4, 0.4, 0.4)])  # static, last one grey
    keep = filter_primitives(scales, opacity, colors)
    assert keep.shape == (T, N) and keep.dtype == bool
    expected = np.ones((T, N), dtype=bool)
    expected[:, 3] = False
    expected[1, 2] = False
    expected[2, 0] = False
    np.testing.assert_array_equal(keep, expected)
    # static scales with per-frame opacity
    keep2 = filter_primitives(scales[0], opacity, None)
    assert keep2.shape == (T, N)
    np.testing.assert_array_equal(keep2, opacity >= 0.05)
    # per-frame colours alone
    pcolors = np.broadcast_to(colors, (T, N, 3)).copy()
    pcolors[0, 0] = 0.3
    keep3 = filter_primitives(None, None, pcolors)
    assert keep3.shape == (T, N)
    assert keep3[:, 0].tolist() == [False, True, True]


def test_non_finite_values_fail():
    scales = np.full((5, 3), 0.2)
    opacity = np.full(5, 0.9)
    colors = np.tile(RED, (5, 1))
    scales[0, 1] = np.nan  # other axes large, still rejected
    opacity[1] = np.nan
    colors[2, 0] = np.nan
    scales[3, 2] = np.inf
    opacity[4] = np.inf
    keep = filter_primitives(scales, opacity, colors)
    assert keep.tolist() == [False, False, False, False, False]
    assert filter_primitives(scales, None, None).tolist() == [False, True, True, False, True]
    assert filter_primitives(None, opacity, None).tolist() == [True, False, True, True, False]
    assert filter_primitives(None, None, colors).tolist() == [True, True, False, True, True]


def test_shape_mismatch_raises():
    with pytest.raises(ValueError):
        filter_primitives(np.full((4, 3), 0.2), np.full(5, 0.9), None)
    with pytest.raises(ValueError):
        filter_primitives(np.full((4, 2), 0.2), None, None)
    with pytest.raises(ValueError):
        filter_primitives(np.full((2, 4, 3), 0.2), np.full((3, 4), 0.9), None)


# ------------------------------------------------------------ cluster_primitives


def test_two_separated_blobs_same_colour():
    rng = np.random.default_rng(0)
    points = np.vstack([blob(rng, (0, 0, 0), 20), blob(rng, (5, 0, 0), 15)])
    colors = np.tile(RED, (35, 1))
    labels = cluster_primitives(points, colors)
    assert labels.dtype.kind == "i"
    assert labels.tolist() == [0] * 20 + [1] * 15


def test_interleaved_blobs_separated_by_colour():
    rng = np.random.default_rng(1)
    N = 40
    points = blob(rng, (0, 0, 0), N, spread=0.3)  # one spatial blob
    is_blue = rng.uniform(size=N) > 0.5
    is_blue[0] = False
    colors = np.where(is_blue[:, None], BLUE, RED).astype(float)
    # exactly two distinct colours: the default 5 groups reduce to 2
    labels = cluster_primitives(points, colors)
    expected = np.where(is_blue, 1, 0)
    assert labels.tolist() == expected.tolist()
    # noisy colours with 2 colour groups
    noisy = np.clip(colors + rng.normal(scale=0.02, size=colors.shape), 0, 1)
    labels2 = cluster_primitives(points, noisy, n_color_groups=2)
    assert labels2.tolist() == expected.tolist()
    # and without the colour stage they would be one cluster
    assert set(dbscan_within_groups(points, np.zeros(N, dtype=int)).tolist()) == {0}


def test_isolated_points_are_noise():
    rng = np.random.default_rng(2)
    points = np.vstack([[10.0, 10, 10], blob(rng, (0, 0, 0), 10), [-10.0, 0, 0],
                        [20.0, 0, 0], [20.5, 0, 0]])  # a pair < min_samples = 3
    colors = np.tile(RED, (len(points), 1))
    labels = cluster_primitives(points, colors)
    assert labels.tolist() == [-1] + [0] * 10 + [-1, -1, -1]
    # the same pair plus a third point becomes a cluster
    points3 = np.vstack([points, [21.0, 0, 0]])
    labels3 = cluster_primitives(points3, np.tile(RED, (len(points3), 1)))
    assert labels3.tolist() == [-1] + [0] * 10 + [-1, 1, 1, 1]


def test_numbering_by_lowest_member_index():
    rng = np.random.default_rng(3)
    # blobs interleaved in index order, in two colours
    centers = [(0, 0, 0), (5, 0, 0), (0, 5, 0), (5, 5, 0)]
    cols = [BLUE, RED, BLUE, RED]
    pts, colors, truth = [], [], []
    order = rng.permutation(np.repeat(np.arange(4), 8))
    for b in order:
        pts.append(blob(rng, centers[b], 1)[0])
        colors.append(cols[b])
        truth.append(int(b))
    labels = cluster_primitives(np.array(pts), np.array(colors, float))
    assert labels.tolist() == canonical(truth)
    # explicit property: the first member of cluster k precedes that of cluster k+1
    firsts = [int(np.flatnonzero(labels == k)[0]) for k in range(labels.max() + 1)]
    assert firsts == sorted(firsts)
    assert labels[0] == 0


def test_deterministic_and_independent_of_kmeans_seed():
    rng = np.random.default_rng(4)
    points = np.vstack([blob(rng, (0, 0, 0), 12), blob(rng, (0, 0, 0), 12),
                        blob(rng, (4, 0, 0), 12)])
    colors = np.vstack([np.tile(RED, (12, 1)), np.tile(BLUE, (12, 1)),
                        np.tile((0.1, 0.8, 0.1), (12, 1))])
    colors = np.clip(colors + rng.normal(scale=0.01, size=colors.shape), 0, 1)
    a = cluster_primitives(points, colors, n_color_groups=3)
    b = cluster_primitives(points, colors, n_color_groups=3)
    np.testing.assert_array_equal(a, b)
    for seed in (1, 7, 123):
        np.testing.assert_array_equal(cluster_primitives(points, colors, n_color_groups=3,
                                                         seed=seed), a)
    assert a.tolist() == [0] * 12 + [1] * 12 + [2] * 12


@pytest.mark.parametrize("eps,min_samples", [(0.7, 3), (0.8, 4), (1.0, 2)])
def test_matches_sklearn_dbscan_single_colour(eps, min_samples):
    rng = np.random.default_rng(5)
    points = np.vstack([
        rng.uniform(0, 4, size=(80, 3)),
        blob(rng, (8, 8, 8), 10, spread=0.2),
        rng.uniform(-6, -2, size=(10, 3)),
    ])
    colors = np.tile(BLUE, (len(points), 1))
    labels = cluster_primitives(points, colors, eps_mm=eps, min_samples=min_samples)
    ref = DBSCAN(eps=eps, min_samples=min_samples).fit(points).labels_
    assert partition(labels) == partition(ref)
    np.testing.assert_array_equal(labels < 0, ref < 0)
    assert labels.tolist() == canonical(ref)  # same partition, canonical numbering
    assert -1 in ref.tolist() and ref.max() >= 1  # non-trivial case


def test_dbscan_within_groups_brute_force():
    rng = np.random.default_rng(6)
    points = rng.uniform(0, 3, size=(60, 3))
    groups = rng.integers(-1, 3, size=60)
    labels = dbscan_within_groups(points, groups, eps_mm=0.8, min_samples=3)
    provisional = np.full(60, -1)
    offset = 0
    for g in (0, 1, 2):
        members = np.flatnonzero(groups == g)
        local = DBSCAN(eps=0.8, min_samples=3).fit(points[members]).labels_
        provisional[members[local >= 0]] = local[local >= 0] + offset
        offset += 1000
    assert labels.tolist() == canonical(provisional)
    assert np.all(labels[groups < 0] == -1)


def test_kmeans_color_groups_numbering_and_reduction():
    colors = np.array([BLUE, RED, BLUE, (0.1, 0.9, 0.1), RED])
    groups, centers = kmeans_color_groups(colors, n_color_groups=5)
    assert groups.tolist() == [0, 1, 0, 2, 1]  # 3 distinct colours -> 3 groups
    np.testing.assert_allclose(centers, [BLUE, RED, (0.1, 0.9, 0.1)], atol=1e-12)
    g1, c1 = kmeans_color_groups(np.tile(RED, (4, 1)))
    assert g1.tolist() == [0, 0, 0, 0]
    np.testing.assert_allclose(c1, [RED])


def test_cluster_shape_mismatch_raises():
    with pytest.raises(ValueError):
        cluster_primitives(np.zeros((5, 3)), np.zeros((4, 3)))


def test_visibility_filter_keeps_what_a_training_pixel_sees():
    visibility = np.array([0.0, 0.0099, 0.01, 0.5, np.nan])
    assert filter_primitives(None, None, None, visibility=visibility).tolist() == \
        [False, False, True, True, False]
    assert filter_primitives(None, None, None, visibility=visibility,
                             min_visibility=0.0).tolist() == [True, True, True, True, False]
    # combined with the others: every test must pass
    opacity = np.array([0.9, 0.9, 0.01, 0.9, 0.9])
    assert filter_primitives(None, opacity, None, visibility=visibility).tolist() == \
        [False, False, False, True, False]
    with pytest.raises(ValueError, match="visibility"):
        filter_primitives(None, None, None, visibility=np.zeros((2, 5)))
    with pytest.raises(ValueError, match="disagree"):
        filter_primitives(None, opacity, None, visibility=visibility[:3])
