"""Generate one synthetic trial: recording, calibration renders, ROIs and ground truth.

A synthetic trial is written exactly as a real rig session would be (a recording of
nine camera streams and chessboard calibration images), plus what no real trial
has: ``gt.h5`` with the phantom's true surface, material points, beads, cameras and
silhouettes in every frame. Everything is a pure function of the parameters and the
seed; nothing is downloaded.

Layout of ``out_dir``::

    recording/            recording.yaml + per-camera PNG folders or composite.mkv
                          (optionally with a planted light-toggle lead-in and
                          per-camera lags: ``lead_in_frames``, ``sync_offsets_frames``)
    calibration/          <camera>.png chessboard views (full resolution by default,
                          with the orientation marker) + metadata.yaml (board spec)
    rois.yaml             R1..R5 spheres (ROI file format of the analysis)
    gt.h5                 synthetic-gt artifact

The preview figures of a trial (``preview_views.png``, ``preview_deformation.png``) are
drawn from these files by :func:`vessel4d.synthetic.figures.synthetic_previews`, not
here: the generator imports no plotting code, so editing a figure reruns no synthesis.
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from tqdm import tqdm

from vessel4d.calibrate.board import Board
from vessel4d.io import write_artifact
from vessel4d.io.recording import RecordingWriter, write_images
from vessel4d.io.regions import write_roi_entries
from vessel4d.synthetic import cameras as cams
from vessel4d.synthetic import deform, phantom, render

log = logging.getLogger("vessel4d")


#: Orientation-dot colours of the calibration board (float RGB in [0, 1]).
MARKER_COLORS = {"blue": (0.15, 0.35, 1.0)}

#: Brightness of a light-off frame relative to the lit scene (room light off, a
#: little stray light left).
LIGHT_OFF_FRACTION = 0.03

BEAD_PALETTE = np.array([[0.95, 0.16, 0.12], [0.88, 0.30, 0.12], [0.92, 0.12, 0.32],
                         [0.75, 0.10, 0.10], [1.00, 0.42, 0.25]])


@dataclass(frozen=True)
class SynthesisConfig:
    """Parameters of one synthetic trial (defaults: a CPU-sized validation trial).

    Attributes
    ----------
    condition : {"bulk", "pull", "bench-cervical", "bench-terminus"}
    magnitude_mm : float or None
        Nominal magnitude; ``None`` takes :data:`vessel4d.synthetic.deform.DEFAULT_MAGNITUDE_MM`.
    n_frames : int
        Frames T (frame 0 undeformed, linear ramp to T - 1).
    fps : float
        Frame rate written to the recording (Hz).
    scale : float
        Resolution scale of the 1360 px views (0.2 -> 272 px) for CPU runs.
    seed : int
    rig : {"paper", "ring"}
    layout : {"cameras", "composite"}
        Per-camera PNG folders or one 3 x 3 composite video.
    variant : {"clean", "benchtop"} or None
        Black background (validation) or clutter, uneven UV-like light and sensor
        noise (exercises segmentation); ``None``: benchtop for the bench-* conditions.
    bead_radius_mm, bead_spacing_mm : float
        Fluorescent beads (real ones are ~0.15 mm in radius; larger so they stay
        visible at reduced resolution).
    n_surface_samples : int
        Dense ground-truth surface samples.
    supersample : int
        Anti-aliasing: s x s rays per pixel.
    voxel_mm : float
        Marching-cubes voxel of the phantom surface.
    roi_radius_mm : float
    board_squares : tuple of int
        Chessboard squares (8 x 6 = 7 x 5 inner corners).
    square_mm : float
    lead_in_frames : int
        Frames L of rest scene recorded before ground-truth frame 0, with the light
        off for the first half and switched on at ``tau = -(L // 2)`` (the planted
        sync event). 0: no lead-in.
    sync_offsets_frames : tuple of int or None
        Per-camera lag d_c >= 0 in frames: camera c's recording frame i shows true
        frame ``tau = i - L - d_c``. None: all zero.
    calibration_scale : float or None
        Resolution scale of the chessboard calibration renders (1.0: full-res 1360 px,
        like a real rig's calibration stills); None: the same as ``scale``.
    board_marker : str or None
        Colour name (see :data:`MARKER_COLORS`) of the orientation dot rendered next
        to the board's first outer corner; None: no marker.
    """

    condition: str = "pull"
    magnitude_mm: float | None = None
    n_frames: int = 20
    fps: float = 20.0
    scale: float = 0.2
    seed: int = 0
    rig: str = "paper"
    layout: str = "cameras"
    variant: str | None = None
    bead_radius_mm: float = 0.35
    bead_spacing_mm: float = 1.2
    n_surface_samples: int = 20_000
    supersample: int = 3
    voxel_mm: float = 0.25
    roi_radius_mm: float = 3.0
    board_squares: tuple[int, int] = render.BOARD_SQUARES
    square_mm: float = render.BOARD_SQUARE_MM
    lead_in_frames: int = 0
    sync_offsets_frames: tuple[int, ...] | None = None
    calibration_scale: float | None = 1.0
    board_marker: str | None = "blue"

    def resolved(self) -> "SynthesisConfig":
        """Copy with ``magnitude_mm`` and ``variant`` filled in and values checked."""
        if self.condition not in deform.CONDITIONS:
            raise ValueError(f"condition must be one of {deform.CONDITIONS}, got {self.condition!r}")
        if self.n_frames < 2:
            raise ValueError(f"n_frames must be >= 2, got {self.n_frames}")
        if self.rig not in cams.RIG_PRESETS:
            raise ValueError(f"rig must be one of {sorted(cams.RIG_PRESETS)}, got {self.rig!r}")
        magnitude = (deform.DEFAULT_MAGNITUDE_MM[self.condition] if self.magnitude_mm is None
                     else float(self.magnitude_mm))
        variant = self.variant or deform.default_variant(self.condition)
        if variant not in ("clean", "benchtop"):
            raise ValueError(f"variant must be 'clean' or 'benchtop', got {variant!r}")
        if int(self.lead_in_frames) != self.lead_in_frames or self.lead_in_frames < 0:
            raise ValueError(f"lead_in_frames must be an integer >= 0, got {self.lead_in_frames}")
        n_cameras = len(cams.RIG_PRESETS[self.rig]().names)
        offsets = self.sync_offsets_frames
        if offsets is not None:
            offsets = tuple(int(d) for d in offsets)
            if len(offsets) != n_cameras or min(offsets) < 0 or \
                    any(int(d) != d for d in self.sync_offsets_frames):
                raise ValueError(f"sync_offsets_frames must be {n_cameras} integers >= 0 (one "
                                 f"per camera), got {self.sync_offsets_frames}")
        if self.calibration_scale is not None and not self.calibration_scale > 0:
            raise ValueError(f"calibration_scale must be > 0 or None, got {self.calibration_scale}")
        if self.board_marker is not None and self.board_marker not in MARKER_COLORS:
            raise ValueError(f"board_marker must be one of {sorted(MARKER_COLORS)} or None, "
                             f"got {self.board_marker!r}")
        values = asdict(self)
        values.update(magnitude_mm=magnitude, variant=variant,
                      board_squares=tuple(self.board_squares),
                      lead_in_frames=int(self.lead_in_frames), sync_offsets_frames=offsets)
        return SynthesisConfig(**values)


def _bead_shader(rest_vertices, faces, beads_rest, bead_colors, radius):
    tree = cKDTree(beads_rest)

    def shade(face_index, barycentric):
        rest_points = np.einsum("mk,mkj->mj", barycentric, rest_vertices[faces[face_index]])
        distance, nearest = tree.query(rest_points, distance_upper_bound=radius)
        albedo = np.broadcast_to(phantom.SILICONE_RGB, rest_points.shape).copy()
        on_bead = np.isfinite(distance)
        # Soft bead edge (30 % of the radius) so beads anti-alias like real spheres.
        weight = np.clip((radius - distance[on_bead]) / (0.3 * radius), 0.0, 1.0)[:, None]
        albedo[on_bead] = (1 - weight) * albedo[on_bead] + weight * bead_colors[nearest[on_bead]]
        return albedo

    return shade


def _clutter(rig_scale_px):
    """Benchtop-like scene pieces: support struts, uneven UV light, dark gradient."""
    import trimesh

    struts = []
    for x, y, tilt in ((24.0, 28.0, 0.0), (-30.0, -22.0, 0.35), (6.0, -38.0, -0.25)):
        strut = trimesh.creation.cylinder(radius=2.5, height=140.0, sections=24)
        rotation = trimesh.transformations.rotation_matrix(tilt, [1, 0, 0])
        strut.apply_transform(rotation)
        strut.apply_translation([x, y, 0.0])
        struts.append((np.asarray(strut.vertices), np.asarray(strut.faces), (0.32, 0.33, 0.55)))

    def illumination(points):
        # A UV lamp below the apparatus: brighter near its axis, dimmer outside.
        r2 = (points[:, 0] - 10.0) ** 2 + (points[:, 1] + 8.0) ** 2
        return 0.55 + 0.45 * np.exp(-r2 / (2 * 28.0**2))

    return struts, illumination


def _gradient_background(width, height):
    top, bottom = np.array([0.05, 0.05, 0.12]), np.array([0.16, 0.12, 0.20])
    v = np.linspace(0, 1, height)[:, None, None]
    return np.broadcast_to(top + (bottom - top) * v, (height, width, 3)).copy()


def synthesize(out_dir, config: SynthesisConfig = SynthesisConfig(), *, progress: bool = True) -> Path:
    """Generate one synthetic trial into ``out_dir`` (see the module docstring).

    Parameters
    ----------
    out_dir : path-like
    config : SynthesisConfig
    progress : bool
        Show a tqdm progress bar over frames.

    Returns
    -------
    pathlib.Path
        ``out_dir``.
    """
    cfg = config.resolved()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(cfg.seed)

    ph = phantom.build_phantom(voxel_mm=cfg.voxel_mm)
    rest, faces = ph.vertices, ph.faces
    deformation = deform.make_deformation(cfg.condition, cfg.magnitude_mm, ph)
    fractions = np.linspace(0.0, 1.0, cfg.n_frames)
    rig = cams.RIG_PRESETS[cfg.rig](scale=cfg.scale)
    n_cameras = len(rig.names)

    beads_rest, bead_faces, bead_bary = phantom.sample_beads(
        rest, faces, spacing_mm=cfg.bead_spacing_mm, seed=cfg.seed, return_location=True)
    bead_colors = np.clip(BEAD_PALETTE[rng.integers(0, len(BEAD_PALETTE), len(beads_rest))]
                          + rng.normal(0, 0.02, (len(beads_rest), 3)), 0, 1)
    sample_faces, sample_bary = phantom.sample_surface(rest, faces, cfg.n_surface_samples,
                                                       seed=cfg.seed + 1)[1:]
    shade = _bead_shader(rest, faces, beads_rest, bead_colors, cfg.bead_radius_mm)

    benchtop = cfg.variant == "benchtop"
    struts, illumination = _clutter(cfg.scale) if benchtop else ((), None)
    width, height = (int(v) for v in rig.image_size[0])
    background = _gradient_background(width, height) if benchtop else (0.0, 0.0, 0.0)

    vertices = np.empty((cfg.n_frames, len(rest), 3))
    coverage = np.zeros((n_cameras, cfg.n_frames, height, width), dtype=np.uint8)
    noise_std = 4.0 if benchtop else 0.0

    def render_frame(t):
        vertices[t] = rest + deformation.displacement(rest, fractions[t])
        views = np.empty((n_cameras, height, width, 3), dtype=np.uint8)
        for c in range(n_cameras):
            result = render.render_mesh(
                rig, c, vertices[t], faces, shade_fn=shade, supersample=cfg.supersample,
                background=background, extra_meshes=struts, illumination=illumination,
                noise_std=noise_std, rng=np.random.default_rng([cfg.seed, c, t]))
            views[c] = result.image
            coverage[c, t] = np.rint(result.coverage * 255)
        return views

    lead_in = cfg.lead_in_frames
    lags = np.asarray(cfg.sync_offsets_frames or (0,) * n_cameras, dtype=np.int64)
    light_on_tau = -(lead_in // 2)
    n_recorded = lead_in + cfg.n_frames + int(lags.max())
    recording_meta = {"synthetic": True, "variant": cfg.variant, "condition": cfg.condition,
                      "magnitude_mm": cfg.magnitude_mm}
    if lead_in or lags.any():
        # Only with a planted event, so that a plain trial's recording is unchanged.
        recording_meta["synthetic_sync"] = {
            "lead_in_frames": lead_in, "offsets_frames": lags.tolist(),
            "light_on_tau": light_on_tau,
            "light_on_recording_frame": (lead_in + light_on_tau + lags).tolist(),
            "gt_frame0_recording_frame": (lead_in + lags).tolist()}
    frames_bar = tqdm(total=cfg.n_frames, desc=f"synthesize {cfg.condition}",
                      disable=not progress, unit="frame")
    # GT renders keyed by true frame tau; a camera lagging d frames needs a render d
    # recording frames after the first camera, so at most max(d) + 1 are held (plus the
    # frame-0 render, kept for the lead-in).
    cache: dict[int, np.ndarray] = {}
    next_t = 0
    with frames_bar, RecordingWriter(out / "recording", rig.names, fps=cfg.fps,
                                     layout=cfg.layout, extra=recording_meta) as recording:
        for i in range(n_recorded):
            taus = i - lead_in - lags
            while next_t <= min(max(int(taus.max()), 0), cfg.n_frames - 1):
                cache[next_t] = render_frame(next_t)
                if next_t == 0:
                    rest_views = cache[0]
                next_t += 1
                frames_bar.update()
            views = np.empty((n_cameras, height, width, 3), dtype=np.uint8)
            for c, tau in enumerate(taus):
                if tau >= 0:
                    views[c] = cache[min(int(tau), cfg.n_frames - 1)][c]
                elif tau >= light_on_tau:
                    views[c] = rest_views[c]       # lead-in, light on: the rest scene
                else:
                    views[c] = _light_off(rest_views[c], noise_std,
                                          np.random.default_rng([cfg.seed, c, i, 1]))
            recording.add_frame(views)
            for key in [k for k in cache if k < min(int(taus.min()) + 1, cfg.n_frames - 1)]:
                del cache[key]

    cal_scale = cfg.scale if cfg.calibration_scale is None else cfg.calibration_scale
    cal_rig = cams.RIG_PRESETS[cfg.rig](scale=cal_scale)
    marker = board_marker_geometry(cfg.board_marker, squares=cfg.board_squares,
                                   square_mm=cfg.square_mm)
    board_meta = {"squares": list(cfg.board_squares),
                  "inner_corners": [cfg.board_squares[0] - 1, cfg.board_squares[1] - 1],
                  "square_mm": cfg.square_mm, "origin": "board centre"}
    if marker is not None:
        board_meta["marker"] = {"color": cfg.board_marker, "rgb": list(marker[0]),
                                "centre_mm": list(marker[1]), "radius_mm": marker[2],
                                "corner": "first"}
    write_images(
        out / "calibration",
        {name: render.render_chessboard(cal_rig, c, squares=cfg.board_squares,
                                        square_mm=cfg.square_mm, marker=marker)
         for c, name in enumerate(cal_rig.names)},
        metadata={"board": board_meta, "synthetic": True, "cameras": list(cal_rig.names),
                  "scale": float(cal_scale),
                  "image_size_px": [int(v) for v in cal_rig.image_size[0]]},
    )

    rois = phantom.roi_definitions(ph, radius_mm=cfg.roi_radius_mm)
    write_roi_entries(out / "rois.yaml", rois,
                      header="ROIs of the SYNTHETIC phantom (landmarks on its centrelines).")

    landmark_names = sorted(k for k, v in ph.landmarks.items() if np.shape(v) == (3,))
    write_artifact(
        out / "gt.h5", "synthetic-gt",
        {
            "time_s": np.arange(cfg.n_frames) / cfg.fps,
            "mesh/vertices": vertices,
            "mesh/faces": faces,
            "mesh/edges": ph.edges,
            "surface/points": np.stack([phantom.surface_points(v, faces, sample_faces, sample_bary)
                                        for v in vertices]),
            "surface/face_index": sample_faces,
            "surface/barycentric": sample_bary,
            "beads/positions": np.stack([phantom.surface_points(v, faces, bead_faces, bead_bary)
                                         for v in vertices]),
            "beads/colors": bead_colors,
            "landmarks/names": landmark_names,
            "landmarks/positions": np.array([ph.landmarks[k] for k in landmark_names]),
            "cameras/names": list(rig.names),
            "cameras/K": rig.K,
            "cameras/R_cam_world": rig.R_cam_world,
            "cameras/t_cam_world": rig.t_cam_world,
            "cameras/image_size": rig.image_size,
            "silhouette_coverage": coverage,
        },
        params=_jsonable(asdict(cfg)),
        attrs={"condition": cfg.condition, "magnitude_mm": cfg.magnitude_mm,
               "variant": cfg.variant, "synthetic": True,
               "deformation": _jsonable(_describe(deformation))},
    )

    log.info("synthetic %s trial written to %s: %d cameras x %d frames, %d vertices, %d beads",
             cfg.condition, out, n_cameras, cfg.n_frames, len(rest), len(beads_rest))
    return out


def board_marker_geometry(color: str | None, *, squares=render.BOARD_SQUARES,
                          square_mm: float = render.BOARD_SQUARE_MM):
    """Orientation dot of the calibration board: ``(rgb, (x, y) mm, radius mm)`` or None.

    The dot sits diagonally outside the board's *first* outer corner (most negative x
    and y, next to the black square (0, 0)): centre 4 mm beyond both edges of the
    squared area, radius 3 mm; (-34.975, -27.23125) mm for the 8 x 6 board of
    7.74375 mm squares. The calibration stage detects it with this definition.
    """
    if color is None:
        return None
    half_x, half_y = 0.5 * squares[0] * square_mm, 0.5 * squares[1] * square_mm
    offset = Board.marker_offset_mm
    return (tuple(float(v) for v in MARKER_COLORS[color]), (-half_x - offset, -half_y - offset),
            Board.marker_radius_mm)


def _light_off(image: np.ndarray, noise_std: float, rng: np.random.Generator) -> np.ndarray:
    """The lit view darkened to :data:`LIGHT_OFF_FRACTION`, plus fresh sensor noise."""
    dark = image.astype(np.float64) * LIGHT_OFF_FRACTION
    if noise_std > 0:
        dark += rng.normal(0.0, noise_std, dark.shape)
    return np.clip(np.rint(dark), 0, 255).astype(np.uint8)


def _describe(deformation) -> dict:
    values = {"type": type(deformation).__name__}
    try:
        values.update(asdict(deformation))
    except TypeError:
        values.update(vars(deformation))
    return values


def _jsonable(value):
    return json.loads(json.dumps(value, default=lambda v: np.asarray(v).tolist()))
