"""Rigid pre-registration of the frames: one translation per frame from the masks alone.

A motion much larger than the vessel is wide (the synthetic 14 mm bulk control moves the
~8 px wide vessel ~40 px) leaves the rendered and the target silhouettes without overlap,
so the photometric loss has no gradient towards it and the deformation field never finds
it. Before training we therefore estimate, for every training frame ``f``, the translation
``T_f`` (mm) that best carries the frame-0 visual-hull points onto the frame-``f``
silhouettes, and the deformation field adds ``T(t)`` (interpolated in time) to its
learnt, local displacement (:meth:`~vessel4d.reconstruct.deformation.DeformationField.\
set_global_translation`).

The criterion compares signed distances to the silhouette boundary (px; negative inside):
a hull point ``p`` should see at ``p + T_f`` in frame ``f`` the signed distance it sees at
``p`` in frame 0, in every view,

    T_f = argmin_T  mean_views mean_points  min((s_vf(pi_v(p + T)) - s_v0(pi_v(p)))^2, tau^2)

Comparing with frame 0 (rather than asking the points to fall inside the masks) cancels the
hull's own looseness, so a still frame gives exactly 0; the signed distance has a slope
inside the silhouette too, so the minimum is sharp. The truncation ``tau`` makes a local
motion (a pulled segment) an outlier instead of a pull on the estimate: on the synthetic
5 mm pull the estimate stays within 0.09 mm of zero, on the 14 mm bulk control it is
14.01 mm (measured; docs/reconstruction.md). Each frame starts from a constant-velocity
prediction of the previous two and is refined with Powell's method through decreasing
truncations (a wide basin first, then a robust fit).
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from scipy.optimize import minimize

from vessel4d.errors import InputError
from vessel4d.reconstruct.jit import compiled, numba_available


def signed_distance_px(mask: np.ndarray) -> np.ndarray:
    """Signed Euclidean distance (px) to the mask boundary: > 0 outside, < 0 inside.

    Parameters
    ----------
    mask : ndarray of bool, shape (H, W)

    Returns
    -------
    ndarray of float32, shape (H, W)
    """
    mask = np.asarray(mask, dtype=np.uint8)
    outside = cv2.distanceTransform(1 - mask, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    inside = cv2.distanceTransform(mask, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return outside - inside


@compiled
def _sample_loops(fields, points, R, t, K):
    """:meth:`_ViewSampler.sample` as loops (compiled by numba)."""
    n_views, height, width = fields.shape
    out = np.empty((n_views, points.shape[0]))
    for v in range(n_views):
        for i in range(points.shape[0]):
            x, y, z = points[i, 0], points[i, 1], points[i, 2]
            cx = R[v, 0, 0] * x + R[v, 0, 1] * y + R[v, 0, 2] * z + t[v, 0]
            cy = R[v, 1, 0] * x + R[v, 1, 1] * y + R[v, 1, 2] * z + t[v, 1]
            cz = R[v, 2, 0] * x + R[v, 2, 1] * y + R[v, 2, 2] * z + t[v, 2]
            a, b = cx / cz, cy / cz
            u = K[v, 0, 0] * a + K[v, 0, 1] * b + K[v, 0, 2]
            w = K[v, 1, 0] * a + K[v, 1, 1] * b + K[v, 1, 2]
            if u != u or w != w:       # NaN: no index from it (the loops do not bounds-check)
                out[v, i] = np.nan
                continue
            u = min(max(u, 0.0), width - 1.0)
            w = min(max(w, 0.0), height - 1.0)
            u0 = min(int(np.floor(u)), width - 2)
            w0 = min(int(np.floor(w)), height - 2)
            fu, fw = u - u0, w - w0
            top = fields[v, w0, u0] * (1 - fu) + fields[v, w0, u0 + 1] * fu
            bottom = fields[v, w0 + 1, u0] * (1 - fu) + fields[v, w0 + 1, u0 + 1] * fu
            out[v, i] = top * (1 - fw) + bottom * fw
    return out


class _ViewSampler:
    """Projects points into every view at once and samples (V, H, W) fields there."""

    def __init__(self, K, R, t, *, use_loops: bool = True):
        self.R = np.ascontiguousarray(R, dtype=np.float64)
        self.t = np.ascontiguousarray(t, dtype=np.float64)
        self.K = np.ascontiguousarray(K, dtype=np.float64)
        self.focal = self.K[:, :2, :2]
        self.centre = self.K[:, :2, 2]
        # Compiled, the loops are several times faster than the array code; as Python
        # they would be far slower, so without numba the array code runs.
        self.loops = _sample_loops if use_loops and numba_available() else None

    def sample(self, fields: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Bilinear samples (V, M) of ``fields`` (V, H, W) at the projections of
        ``points`` (M, 3), clamped at the border (a point leaving the image keeps the
        edge distance), as ``map_coordinates(order=1, mode="nearest")`` per view."""
        if self.loops is not None:
            return self.loops(fields, np.ascontiguousarray(points, dtype=np.float64),
                              self.R, self.t, self.K)
        n_views, height, width = fields.shape
        # matmul, not einsum: einsum's generic loop is ~15x slower here.
        cam = points @ self.R.transpose(0, 2, 1) + self.t[:, None, :]
        uv = (cam[..., :2] / cam[..., 2:3]) @ self.focal.transpose(0, 2, 1)
        uv += self.centre[:, None, :]
        u = np.clip(uv[..., 0], 0.0, width - 1.0)
        v = np.clip(uv[..., 1], 0.0, height - 1.0)
        u0 = np.minimum(np.floor(u), width - 2).astype(np.int64)
        v0 = np.minimum(np.floor(v), height - 2).astype(np.int64)
        fu, fv = u - u0, v - v0
        flat = fields.reshape(-1)
        base = (np.arange(n_views)[:, None] * height + v0) * width + u0
        top = flat.take(base) * (1 - fu) + flat.take(base + 1) * fu
        bottom = flat.take(base + width) * (1 - fu) + flat.take(base + width + 1) * fu
        return top * (1 - fv) + bottom * fv


def silhouette_translations(masks, K, R, t, points, *,
                            truncation_px: Sequence[float] = (20.0, 6.0, 2.0),
                            tolerance_mm: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame rigid translation of ``points`` that keeps their silhouette distances.

    Parameters
    ----------
    masks : array_like of bool, shape (V, F, H, W)
        Vessel masks of every view and training frame (frame 0 first).
    K : array_like, shape (V, 3, 3)
        Intrinsics at the masks' resolution (px).
    R : array_like, shape (V, 3, 3)
        World -> camera rotations.
    t : array_like, shape (V, 3)
        World -> camera translations (mm).
    points : array_like, shape (M, 3)
        Points on the object at frame 0 (mm), e.g. the visual-hull surface.
    truncation_px : sequence of float, keyword-only
        Decreasing residual truncations ``tau`` (px) of the successive refinements.
    tolerance_mm : float, keyword-only
        Powell's step tolerance (mm).

    Returns
    -------
    translations : ndarray, shape (F, 3)
        ``T_f`` (mm, world frame); ``T_0`` is 0.
    residual_px : ndarray, shape (F,)
        Root-mean-square signed-distance mismatch (px, truncated at the last ``tau``) at
        ``T_f``: ~0 for a rigid translation, larger where part of the object moved on
        its own.

    Raises
    ------
    InputError
        Shapes that disagree, no points, a frame-0 view without mask pixels or a
        truncation schedule that is not positive.
    """
    masks = np.asarray(masks, dtype=bool)
    points = np.asarray(points, dtype=np.float64)
    if masks.ndim != 4:
        raise InputError(f"registration: masks must be (views, frames, H, W), got shape "
                         f"{masks.shape}")
    n_views, n_frames = masks.shape[:2]
    K, R, t = np.asarray(K, float), np.asarray(R, float), np.asarray(t, float)
    if K.shape != (n_views, 3, 3) or R.shape != (n_views, 3, 3) or t.shape != (n_views, 3):
        raise InputError(f"registration: K {K.shape}, R {R.shape}, t {t.shape} do not match "
                         f"{n_views} views")
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise InputError(f"registration: points must be a non-empty (M, 3) array, got shape "
                         f"{points.shape}")
    taus = [float(x) for x in truncation_px]
    if not taus or min(taus) <= 0:
        raise InputError(f"registration: truncation_px must be positive, got {list(truncation_px)}")
    empty = [v for v in range(n_views) if not masks[v, 0].any()]
    if empty:
        raise InputError(f"registration: frame 0 of views {empty} has an empty mask")

    sampler = _ViewSampler(K, R, t)
    reference = sampler.sample(np.stack([signed_distance_px(masks[v, 0])
                                         for v in range(n_views)]), points)

    def cost(T, fields, tau):
        # The same mean over views of the per-view means: every view has M points.
        return np.mean(np.minimum((sampler.sample(fields, points + T) - reference) ** 2,
                                  tau * tau))

    translations = np.zeros((n_frames, 3))
    residual = np.zeros(n_frames)
    for f in range(1, n_frames):
        fields = np.stack([signed_distance_px(masks[v, f]) for v in range(n_views)])
        T = translations[f - 1] + (translations[f - 1] - translations[f - 2] if f >= 2 else 0.0)
        for tau in taus:
            T = minimize(cost, T, args=(fields, tau), method="Powell",
                         options={"xtol": tolerance_mm, "ftol": 1e-8}).x
        translations[f] = T
        residual[f] = np.sqrt(cost(T, fields, taus[-1]))
    return translations, residual


__all__ = ["signed_distance_px", "silhouette_translations"]
