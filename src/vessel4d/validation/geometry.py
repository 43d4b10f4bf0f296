"""Point-set metrics of the synthetic validation (paper Eq. 9 and Sec. 3).

All point sets are ``(N, 3)`` arrays in mm. Nearest neighbours come from
:class:`scipy.spatial.cKDTree` (exact queries, ``eps = 0``), so every distance
equals the brute-force minimum over the full pairwise distance matrix while
staying ``O(N log N)``. Queries run single-threaded on purpose: the results do
not depend on the thread count, and a metric called inside a worker pool should
not spawn threads of its own.

Normalised Chamfer distance, as reported in the paper::

    cd_norm = chamfer(pred, gt)["symmetric"] / median_spacing(gt_frames[0])
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "chamfer",
    "directed_distances",
    "frame_to_frame_cd",
    "median_spacing",
    "precision_recall_fscore",
    "temporal_cd_disagreement",
]


# ----------------------------------------------------------------------- inputs


def _as_points(points, name: str) -> np.ndarray:
    """Validated float64 copy-or-view of an ``(N, 3)`` point set with ``N >= 1``."""
    try:
        x = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an (N, 3) array of points in mm: {exc}") from None
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"{name} must be an (N, 3) array of points in mm, got shape {x.shape}")
    if x.shape[0] == 0:
        raise ValueError(f"{name} is empty: at least one point is needed")
    if not np.isfinite(x).all():
        # A NaN would silently poison every nearest-neighbour distance.
        bad = np.flatnonzero(~np.isfinite(x).all(axis=1))[:5].tolist()
        raise ValueError(f"{name} contains NaN or inf (points {bad})")
    return x


def _as_frames(frames, name: str) -> list[np.ndarray]:
    """Validated list of ``T >= 2`` point sets from a sequence or a ``(T, N, 3)`` array."""
    if isinstance(frames, np.ndarray):
        # A bare (N, 3) array would otherwise iterate as N "frames" of shape (3,).
        if frames.ndim != 3:
            raise ValueError(
                f"{name} must be a (T, N, 3) array or a sequence of (N_t, 3) arrays, "
                f"got an array of shape {frames.shape}"
            )
        items = list(frames)
    elif isinstance(frames, Sequence) and not isinstance(frames, (str, bytes)):
        items = list(frames)
    else:
        raise ValueError(
            f"{name} must be a (T, N, 3) array or a sequence of (N_t, 3) arrays, "
            f"got {type(frames).__name__}"
        )
    if len(items) < 2:
        raise ValueError(f"{name} must hold at least 2 frames, got {len(items)}")
    return [_as_points(f, f"{name}[{t}]") for t, f in enumerate(items)]


# -------------------------------------------------------------------- distances


def _nearest(tree: cKDTree, query: np.ndarray) -> np.ndarray:
    """Distance (mm) from each query point to its nearest point in ``tree``."""
    d, _ = tree.query(query, k=1)
    return np.asarray(d, dtype=np.float64)


def _symmetric_cd(a: np.ndarray, tree_a: cKDTree, b: np.ndarray, tree_b: cKDTree) -> float:
    return float(_nearest(tree_b, a).mean() + _nearest(tree_a, b).mean())


def directed_distances(pred, gt) -> tuple[np.ndarray, np.ndarray]:
    """Nearest-neighbour distances in both directions.

    Parameters
    ----------
    pred : array_like, shape (P, 3)
        Reconstructed points in mm.
    gt : array_like, shape (G, 3)
        Ground-truth points in mm.

    Returns
    -------
    d_p2g : ndarray, shape (P,)
        ``min_g ||p - g||`` for every ``p`` in ``pred``, mm.
    d_g2p : ndarray, shape (G,)
        ``min_p ||g - p||`` for every ``g`` in ``gt``, mm.

    Raises
    ------
    ValueError
        If either set is empty, not ``(N, 3)`` or contains NaN / inf.
    """
    p = _as_points(pred, "pred")
    g = _as_points(gt, "gt")
    return _nearest(cKDTree(g), p), _nearest(cKDTree(p), g)


def chamfer(pred, gt) -> dict:
    """Symmetric Chamfer distance (paper Eq. 9) and its two directed terms.

    ``CD(P, G) = mean_p min_g ||p - g|| + mean_g min_p ||g - p||``: the SUM of
    the two directed means, not their average.

    Parameters
    ----------
    pred : array_like, shape (P, 3)
        Reconstructed points in mm.
    gt : array_like, shape (G, 3)
        Ground-truth points in mm.

    Returns
    -------
    cd : dict
        ``{"p2g": float, "g2p": float, "symmetric": float}``, all in mm, with
        ``symmetric = p2g + g2p``. ``p2g`` measures accuracy (spurious
        points), ``g2p`` completeness (missed surface).

    Raises
    ------
    ValueError
        If either set is empty, not ``(N, 3)`` or contains NaN / inf.
    """
    d_p2g, d_g2p = directed_distances(pred, gt)
    p2g = float(d_p2g.mean())
    g2p = float(d_g2p.mean())
    return {"p2g": p2g, "g2p": g2p, "symmetric": p2g + g2p}


def precision_recall_fscore(pred, gt, *, tau_mm: float = 1.0) -> tuple[float, float, float]:
    """Precision, recall and F-score at distance threshold ``tau_mm``.

    Precision is the fraction of ``pred`` points with ``d_{P->G} < tau`` and
    recall the fraction of ``gt`` points with ``d_{G->P} < tau`` (both STRICT:
    a point exactly at ``tau`` does not count). ``F = 2 P R / (P + R)``, and 0
    when ``P + R = 0``. A sparse but accurate reconstruction (a subsample of
    the ground truth) has precision 1 and a lower recall.

    Parameters
    ----------
    pred : array_like, shape (P, 3)
        Reconstructed points in mm.
    gt : array_like, shape (G, 3)
        Ground-truth points in mm.
    tau_mm : float, keyword-only
        Distance threshold in mm (paper: 1 mm); finite and > 0.

    Returns
    -------
    precision, recall, fscore : float
        Each in ``[0, 1]``.

    Raises
    ------
    ValueError
        On invalid point sets or a non-positive / non-finite ``tau_mm``.
    """
    tau = float(tau_mm)
    if not np.isfinite(tau) or tau <= 0:
        raise ValueError(f"tau_mm must be a finite distance > 0 mm, got {tau_mm!r}")
    d_p2g, d_g2p = directed_distances(pred, gt)
    precision = float(np.count_nonzero(d_p2g < tau) / d_p2g.size)
    recall = float(np.count_nonzero(d_g2p < tau) / d_g2p.size)
    total = precision + recall
    fscore = 2.0 * precision * recall / total if total > 0 else 0.0
    return precision, recall, float(fscore)


def median_spacing(points) -> float:
    """Median distance from each point to its nearest OTHER point (``d_GT``).

    Used to normalise the Chamfer distance (``CD_norm = CD / d_GT``, with
    ``d_GT`` taken on the ground truth at t = 0). Duplicate points are distinct
    points at distance 0, so they count as 0.

    Parameters
    ----------
    points : array_like, shape (N, 3)
        Points in mm, ``N >= 2``.

    Returns
    -------
    spacing : float
        mm.

    Raises
    ------
    ValueError
        If fewer than 2 points, not ``(N, 3)`` or NaN / inf.
    """
    x = _as_points(points, "points")
    if len(x) < 2:
        raise ValueError("points must hold at least 2 points to define a spacing")
    # k = 2: the first neighbour is the point itself (distance 0); with duplicates
    # the second is a coincident point, also at distance 0, as intended.
    d, _ = cKDTree(x).query(x, k=2)
    return float(np.median(d[:, 1]))


# --------------------------------------------------------------------- temporal


def frame_to_frame_cd(frames) -> np.ndarray:
    """Symmetric Chamfer distance between consecutive frames.

    Parameters
    ----------
    frames : sequence of array_like (N_t, 3), or ndarray (T, N, 3)
        ``T >= 2`` point sets in mm; ``N_t`` may vary per frame.

    Returns
    -------
    cd : ndarray, shape (T - 1,)
        ``cd[t] = CD(frames[t], frames[t + 1])``, mm.

    Raises
    ------
    ValueError
        If fewer than 2 frames, or a frame is empty, not ``(N, 3)`` or NaN / inf
        (the message names the frame).
    """
    return _frame_to_frame_cd(_as_frames(frames, "frames"))


def _frame_to_frame_cd(frames: list[np.ndarray]) -> np.ndarray:
    out = np.empty(len(frames) - 1)
    # Each frame's tree serves two pairs; keep only the previous one alive.
    prev, prev_tree = frames[0], cKDTree(frames[0])
    for t in range(len(frames) - 1):
        cur = frames[t + 1]
        cur_tree = cKDTree(cur)
        out[t] = _symmetric_cd(prev, prev_tree, cur, cur_tree)
        prev, prev_tree = cur, cur_tree
    return out


def temporal_cd_disagreement(pred_frames, gt_frames) -> tuple[float, float]:
    """Disagreement of frame-to-frame motion between reconstruction and truth.

    With ``CD_pred_t = CD(P_t, P_{t+1})`` and ``CD_gt_t = CD(G_t, G_{t+1})`` for
    ``t = 0 .. T-2``::

        delta     = (1 / (T - 1)) sum_t |CD_pred_t - CD_gt_t|      (mm)
        delta_rel = delta / median_t(CD_gt_t)                      (dimensionless)

    Parameters
    ----------
    pred_frames : sequence of array_like (N_t, 3), or ndarray (T, N, 3)
        Reconstructed point sets in mm, ``T >= 2``.
    gt_frames : sequence of array_like (M_t, 3), or ndarray (T, M, 3)
        Ground-truth point sets in mm, same ``T``.

    Returns
    -------
    delta_mm : float
        Mean absolute disagreement, mm.
    delta_rel : float
        ``delta_mm`` relative to the median ground-truth frame-to-frame CD.

    Raises
    ------
    ValueError
        On invalid frames, differing frame counts, or a median ground-truth
        frame-to-frame CD of 0 (a static truth leaves ``delta_rel`` undefined;
        raising keeps the result NaN-free).
    """
    pred = _as_frames(pred_frames, "pred_frames")
    gt = _as_frames(gt_frames, "gt_frames")
    if len(pred) != len(gt):
        raise ValueError(
            f"pred_frames and gt_frames must hold the same number of frames, "
            f"got {len(pred)} and {len(gt)}"
        )
    cd_pred = _frame_to_frame_cd(pred)
    cd_gt = _frame_to_frame_cd(gt)
    delta = float(np.mean(np.abs(cd_pred - cd_gt)))
    scale = float(np.median(cd_gt))
    if scale <= 0:
        raise ValueError(
            "median frame-to-frame Chamfer distance of gt_frames is 0 mm (the ground "
            "truth does not move), so delta_rel is undefined"
        )
    return delta, delta / scale
