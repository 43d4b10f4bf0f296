"""Condition-level validation of one trial against its ground truth (arrays only).

The paper's Table 1 / S1 row of a trial: geometric metrics at the last frame (P =
tracked graph vertices, G = dense ground-truth surface samples), temporal Chamfer
disagreement over all frames, and the ROI errors of the max-median displacement and
stress proxy against the same ROI spheres on the ground-truth mesh graph (the paper's
definition) and, as a diagnostic, against the ground truth carried by the reconstruction's
own graph (:func:`gt_on_graph_roi_max_medians`).
"""

from __future__ import annotations

import numpy as np

from vessel4d import metrics
from vessel4d.metrics import StressSettings
from vessel4d.validation.geometry import (
    chamfer,
    directed_distances,
    median_spacing,
    precision_recall_fscore,
    temporal_cd_disagreement,
)

TAUS_MM = (1.0, 2.0, 3.0)


def geometric_metrics(pred_frames: np.ndarray, gt_frames: np.ndarray, *,
                      taus_mm=TAUS_MM) -> dict[str, float]:
    """CD terms, CD_norm, Delta CD and P/R/F at each tau.

    Parameters
    ----------
    pred_frames : ndarray, shape (T, K, 3)
        Reconstructed (tracked) points per frame (mm).
    gt_frames : ndarray, shape (T, M, 3)
        Ground-truth surface samples per frame (mm).
    taus_mm : sequence of float
        Tolerances for precision, recall and F-score.

    Returns
    -------
    dict
        ``cd_p2g_mm``, ``cd_g2p_mm``, ``cd_mm`` (their sum, Eq. 9), ``cd_norm``
        (CD / median nearest-neighbour spacing of the GT points at t = 0, the paper's
        definition), ``cd_norm_recon`` (CD / that spacing of the reconstructed points at
        t = 0: our GT is sampled ~6x more densely than the paper's, whose Table S1 implies
        0.6 mm, so ``cd_norm`` is not comparable with its ~3 and this one is closer),
        ``gt_spacing_mm``, ``recon_spacing_mm``, ``gap_max_mm`` (the largest distance from a
        ground-truth point to the nearest reconstructed one: a vessel segment without
        tracked vertices shows here), ``delta_cd_mm``, ``delta_cd_rel`` and
        ``precision_<tau>mm``, ``recall_<tau>mm``, ``fscore_<tau>mm``; the non-temporal
        ones at the last frame.
    """
    last_pred, last_gt = pred_frames[-1], gt_frames[-1]
    cd = chamfer(last_pred, last_gt)
    _, g2p = directed_distances(last_pred, last_gt)
    delta_mm, delta_rel = temporal_cd_disagreement(pred_frames, gt_frames)
    gt_spacing, recon_spacing = median_spacing(gt_frames[0]), median_spacing(pred_frames[0])
    out = {"cd_p2g_mm": cd["p2g"], "cd_g2p_mm": cd["g2p"], "cd_mm": cd["symmetric"],
           "cd_norm": cd["symmetric"] / gt_spacing,
           "cd_norm_recon": cd["symmetric"] / recon_spacing,
           "gt_spacing_mm": gt_spacing, "recon_spacing_mm": recon_spacing,
           "gap_max_mm": float(g2p.max()),
           "delta_cd_mm": delta_mm, "delta_cd_rel": delta_rel}
    for tau in taus_mm:
        p, r, f = precision_recall_fscore(last_pred, last_gt, tau_mm=tau)
        out[f"precision_{tau:g}mm"], out[f"recall_{tau:g}mm"], out[f"fscore_{tau:g}mm"] = p, r, f
    return out


def gt_roi_max_medians(mesh_vertices: np.ndarray, mesh_edges: np.ndarray, rois, *,
                       youngs_modulus_mpa: float = StressSettings.youngs_modulus_mpa,
                       poisson_ratio: float = StressSettings.poisson_ratio) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth max-median ROI displacement and stress proxy on the mesh graph.

    Membership is taken at t = 0 (vertices within each sphere), exactly as for the
    reconstruction; the stress proxy uses the same Neo-Hookean mapping on the mesh
    edges.

    Parameters
    ----------
    mesh_vertices : ndarray, shape (T, V, 3)
    mesh_edges : ndarray of int, shape (E, 2)
    rois : sequence of objects with ``name``, ``center_mm``, ``radius_mm``

    Returns
    -------
    displacement_mm, stress_mpa : ndarray, shape (R,)
    """
    members = [(roi.name, metrics.sphere_roi(mesh_vertices[0], roi.center_mm, roi.radius_mm))
               for roi in rois]
    return _roi_max_medians(mesh_vertices, mesh_edges, members,
                            youngs_modulus_mpa=youngs_modulus_mpa, poisson_ratio=poisson_ratio)


def _roi_max_medians(vertices, edges, named_members, *, youngs_modulus_mpa, poisson_ratio):
    """Max-median displacement and stress proxy of each ROI (``(name, member indices)``)."""
    stress = metrics.neo_hookean_stress(metrics.edge_stretch(vertices, edges),
                                        youngs_modulus_mpa=youngs_modulus_mpa,
                                        poisson_ratio=poisson_ratio)
    disp, sigma = [], []
    for name, members in named_members:
        disp.append(metrics.max_median(metrics.roi_displacement(vertices, members, name=name))[0])
        sigma.append(metrics.max_median(metrics.roi_stress(stress, edges, members, name=name))[0])
    return np.array(disp), np.array(sigma)


def roi_max_median_strains(vertices: np.ndarray, faces: np.ndarray,
                           roi_membership: np.ndarray) -> np.ndarray:
    """Max-median ROI surface strain (median E1 over the ROI's triangles, temporal max).

    Parameters
    ----------
    vertices : ndarray, shape (T, K, 3)
        Vertex trajectories (mm).
    faces : ndarray of int, shape (F, 3)
        Surface triangles.
    roi_membership : ndarray of bool, shape (R, K)
        ROI members among the vertices.

    Returns
    -------
    strain : ndarray, shape (R,)
        Dimensionless; NaN for an ROI without a triangle.
    """
    e1 = metrics.surface_strain(vertices, faces)[0][..., 0]
    return np.array([
        metrics.max_median_or_nan(metrics.roi_strain(e1, faces, np.flatnonzero(member)))[0]
        for member in np.asarray(roi_membership, dtype=bool)])


def gt_roi_max_median_strains(mesh_vertices: np.ndarray, mesh_faces: np.ndarray,
                              rois) -> np.ndarray:
    """Ground-truth max-median ROI surface strain on the mesh's own triangles.

    ROI membership as in :func:`gt_roi_max_medians` (mesh vertices within each sphere
    at t = 0); the same definitions as the reconstruction's
    (:func:`vessel4d.metrics.surface_strain`, :func:`vessel4d.metrics.roi_strain`).

    Parameters
    ----------
    mesh_vertices : ndarray, shape (T, V, 3)
    mesh_faces : ndarray of int, shape (F, 3)
    rois : sequence of objects with ``center_mm``, ``radius_mm``

    Returns
    -------
    strain : ndarray, shape (R,)
    """
    rest = np.asarray(mesh_vertices)[0]
    membership = [np.linalg.norm(rest - np.asarray(roi.center_mm, float), axis=1)
                  <= roi.radius_mm for roi in rois]
    return roi_max_median_strains(mesh_vertices, mesh_faces, np.array(membership))


def true_trajectories(points_mm: np.ndarray, condition: str, magnitude_mm: float,
                      gt_points: np.ndarray, *, tolerance_mm: float = 0.01) -> np.ndarray | None:
    """The synthetic phantom's known deformation evaluated at arbitrary rest points.

    The condition's displacement field (:func:`vessel4d.synthetic.deform.make_deformation`)
    is defined in 3-D, so it moves a point inside the wall (where the reconstruction's
    vertices sit) as the material there moves. It is used only when it reproduces the
    ground truth's own surface samples within ``tolerance_mm`` in every frame (the same
    phantom, magnitude and frame ramp); otherwise the trial's motion is not known away from
    those samples and None is returned.

    Parameters
    ----------
    points_mm : ndarray, shape (K, 3)
        Rest positions (mm).
    condition : str
        The ground truth's ``condition`` attribute.
    magnitude_mm : float
        Its ``magnitude_mm`` attribute.
    gt_points : ndarray, shape (T, S, 3)
        The ground truth's surface samples per frame (mm).
    tolerance_mm : float, keyword-only
        Largest deviation from them accepted (mm; the stored samples are interpolated on
        the deformed mesh, ~1 um from the field).

    Returns
    -------
    ndarray, shape (T, K, 3), or None
    """
    from vessel4d.synthetic.deform import deform_points, make_deformation

    gt = np.asarray(gt_points, dtype=np.float64)
    try:
        deformation = make_deformation(str(condition), float(magnitude_mm))
    except ValueError:
        return None
    if np.abs(deform_points(deformation, gt[0], len(gt)) - gt).max() > tolerance_mm:
        return None
    return deform_points(deformation, np.asarray(points_mm, dtype=np.float64), len(gt))


def gt_on_graph_roi_max_medians(true_vertices: np.ndarray, edges: np.ndarray,
                                roi_membership: np.ndarray, *,
                                youngs_modulus_mpa: float = StressSettings.youngs_modulus_mpa,
                                poisson_ratio: float = StressSettings.poisson_ratio
                                ) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth max-median ROI displacement and stress proxy on the reconstruction's
    own graph.

    The graph's vertices moved by the true motion (:func:`true_trajectories`), the metrics
    taken on the graph's own edges and ROI members. The paper's ground truth
    (:func:`gt_roi_max_medians`) takes them on the ground-truth mesh's edges instead, so
    its comparison with ours mixes the reconstruction's error with the difference between
    the two edge sets; this one isolates the former.

    Parameters
    ----------
    true_vertices : ndarray, shape (T, K, 3)
        The graph's vertices moved by the true motion (mm).
    edges : ndarray of int, shape (E, 2)
        The graph's edges.
    roi_membership : ndarray of bool, shape (R, K)
        ROI members among the vertices (as the metrics stage chose them).

    Returns
    -------
    displacement_mm, stress_mpa : ndarray, shape (R,)
    """
    members = [(f"ROI {k}", np.flatnonzero(member))
               for k, member in enumerate(np.asarray(roi_membership, dtype=bool))]
    return _roi_max_medians(true_vertices, edges, members,
                            youngs_modulus_mpa=youngs_modulus_mpa, poisson_ratio=poisson_ratio)


def roi_errors(gt_displacement: np.ndarray, displacement: np.ndarray,
               gt_stress: np.ndarray, stress: np.ndarray, *,
               gt_strain: np.ndarray | None = None,
               strain: np.ndarray | None = None) -> dict[str, float]:
    """Condition-level ROI errors (Ours - GT), aggregated over the ROIs.

    Per ROI the displacement error is ``d_ours - d_gt`` (mm) and in percent of
    ``d_gt``; the stress error is ``s_ours - s_gt`` (MPa). Each is aggregated over the
    ROIs twice: as the **mean absolute value** (``..._abs``; the paper's Table 1
    "regional displacement error" and "stress bias", whose values are all positive while
    its per-ROI errors in Table S2 are mostly negative) and as the **signed mean**
    (``..._signed``; errors of opposite sign cancel). Percentages are undefined for an
    ROI that does not move in the ground truth (d_gt = 0); they are averaged over the
    ROIs that do (NaN if none does). With ``gt_strain`` and ``strain`` (max-median
    E1), the strain error ``e_ours - e_gt`` is aggregated the same way over the ROIs
    where both are defined (``strain_error_abs``, ``strain_error_signed``; NaN if none).
    """
    gt_displacement = np.asarray(gt_displacement, dtype=float)
    d_err = np.asarray(displacement) - gt_displacement
    moving = gt_displacement > 0
    d_pct = 100.0 * d_err[moving] / gt_displacement[moving]
    s_err = np.asarray(stress) - np.asarray(gt_stress)
    out = {
        "displacement_error_mm_abs": float(np.abs(d_err).mean()),
        "displacement_error_mm_signed": float(d_err.mean()),
        "displacement_error_pct_abs": float(np.abs(d_pct).mean()) if moving.any() else float("nan"),
        "displacement_error_pct_signed": float(d_pct.mean()) if moving.any() else float("nan"),
        "stress_bias_mpa_abs": float(np.abs(s_err).mean()),
        "stress_bias_mpa_signed": float(s_err.mean()),
    }
    if (gt_strain is None) != (strain is None):
        raise ValueError("roi_errors: give both gt_strain and strain, or neither")
    if strain is not None:
        e_err = np.asarray(strain, dtype=float) - np.asarray(gt_strain, dtype=float)
        e_err = e_err[np.isfinite(e_err)]
        out["strain_error_abs"] = float(np.abs(e_err).mean()) if e_err.size else float("nan")
        out["strain_error_signed"] = float(e_err.mean()) if e_err.size else float("nan")
    return out
