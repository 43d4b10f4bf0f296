"""Specifications of every HDF5 artifact vessel4d writes.

Each artifact format is a :class:`FormatSpec`: a name (stored in the root attribute
``vessel4d-format``), a semantic version (``format-version``) and the datasets it
holds, each with dims, unit, dtype and a one-line doc. The writer refuses datasets
that are not in the spec and the reader checks them against it, so this module and
``docs/artifacts.md`` (kept in step by a test) are the single description of the
on-disk formats.
"""

from __future__ import annotations

from dataclasses import dataclass, field

#: Dimensions whose length is fixed by definition.
FIXED_DIM_SIZES = {"xyz": 3, "rgb": 3, "endpoint": 2, "principal": 2, "quaternion": 4,
                   "corner": 3, "row": 3, "col": 3, "wh": 2, "uv": 2, "box": 4}


@dataclass(frozen=True)
class DatasetSpec:
    """One dataset of an artifact.

    Attributes
    ----------
    name : str
        Path inside the file, e.g. ``"positions"`` or ``"scf/vertices"``.
    dims : tuple of tuple of str
        Allowed dimension names, one tuple per accepted layout (most datasets have
        exactly one; ``scales`` may be static or per frame).
    unit : str
        ``mm``, ``s``, ``MPa``, ``px`` or ``1`` (dimensionless).
    dtype : str
        ``float32``, ``float64``, ``uint8``, ``int32``, ``int64``, ``bool`` or ``str``.
    doc : str
        One-line description stored in the dataset's ``doc`` attribute.
    required : bool
        Whether a valid file must contain it.
    """

    name: str
    dims: tuple[tuple[str, ...], ...]
    unit: str
    dtype: str
    doc: str
    required: bool = True


@dataclass(frozen=True)
class FormatSpec:
    """An artifact format: name, version, datasets and root attributes."""

    name: str
    version: str
    doc: str
    datasets: tuple[DatasetSpec, ...]
    attrs: dict[str, str] = field(default_factory=dict)

    def dataset(self, name: str) -> DatasetSpec:
        """Return the spec of dataset ``name`` (KeyError when not part of the format)."""
        for spec in self.datasets:
            if spec.name == name:
                return spec
        raise KeyError(f"dataset {name!r} is not part of the {self.name!r} format")


def _d(name, dims, unit, dtype, doc, required=True):
    layouts = dims if isinstance(dims[0], tuple) else (tuple(dims),)
    return DatasetSpec(name, layouts, unit, dtype, doc, required)


TRAJECTORIES = FormatSpec(
    name="trajectories",
    version="1.1.0",  # 1.1: optional visibility
    doc="Per-frame Gaussian primitives of a reconstruction (or an imported export).",
    datasets=(
        _d("positions", ("frame", "primitive", "xyz"), "mm", "float32",
           "primitive centres per frame, world frame"),
        _d("colors", ("primitive", "rgb"), "1", "float32",
           "primitive colour at t = 0, RGB in [0, 1]"),
        _d("opacity", ("primitive",), "1", "float32",
           "primitive opacity in [0, 1] (after the sigmoid)", required=False),
        _d("scales", (("primitive", "xyz"), ("frame", "primitive", "xyz")), "mm", "float32",
           "1-sigma axis lengths of each primitive (static or per frame)", required=False),
        _d("time_s", ("frame",), "s", "float64", "frame times, t = 0 at pullback onset"),
        _d("valid", ("frame", "primitive"), "1", "bool",
           "False where a primitive is missing in a frame", required=False),
        _d("visibility", ("primitive",), "1", "float32",
           "largest compositing weight alpha T of the primitive over every training pixel "
           "(view and frame) of the reconstruction, in [0, 1]; 0: no pixel sees it",
           required=False),
    ),
    attrs={"source_format": "format the primitives were imported from"},
)

CLUSTERS = FormatSpec(
    name="clusters",
    version="1.0.0",
    doc="Primitive filtering and two-stage (KMeans RGB, DBSCAN XYZ) clustering at t = 0.",
    datasets=(
        _d("keep", ("primitive",), "1", "bool",
           "primitive passed the radius/opacity/colour filters (and is valid) at t = 0"),
        _d("color_group", ("primitive",), "1", "int32",
           "KMeans colour group of kept primitives; -1 for filtered ones"),
        _d("labels", ("primitive",), "1", "int32",
           "cluster id 0..K-1; -1 for filtered primitives and DBSCAN noise"),
        _d("color_centers", ("color_group", "rgb"), "1", "float32",
           "KMeans colour-group centres"),
        _d("cluster_sizes", ("cluster",), "1", "int32", "member primitives per cluster"),
        _d("valid", ("frame", "primitive"), "1", "bool",
           "per-frame validity used for tracking (input validity and per-frame filters)"),
    ),
    attrs={
        "filters_applied": "JSON list of the primitive filters that were applied",
        "filters_skipped": "JSON list of filters skipped because their input was absent",
    },
)

GRAPH = FormatSpec(
    name="graph",
    version="2.0.0",  # 2.0: faces
    doc="Fixed edge graph on the cluster centroids at t = 0 (pruned Delaunay, optionally curated).",
    datasets=(
        _d("rest_positions", ("vertex", "xyz"), "mm", "float64", "vertex positions x_k(0)"),
        _d("cluster_ids", ("vertex",), "1", "int32", "cluster id (clusters artifact) of each vertex"),
        _d("edges", ("edge", "endpoint"), "1", "int32",
           "vertex index pairs (i < j), rows sorted lexicographically"),
        _d("rest_lengths", ("edge",), "mm", "float64", "edge lengths at t = 0"),
        _d("faces", ("face", "corner"), "1", "int32",
           "surface triangles: Delaunay triangles whose three sides are edges (rows "
           "ascending, sorted; params faces_method, min_face_angle_deg)"),
    ),
    attrs={
        "candidate_edges": "number of unique Delaunay candidate edges",
        "length_mean_mm": "mean candidate edge length",
        "length_std_mm": "population std of candidate edge lengths",
        "length_threshold_mm": "pruning threshold mean + gamma * std",
        "curated": "whether a curation file was applied",
        "curation_summary": "JSON: what the curation removed",
        "faces_vertex_coverage": "fraction of the vertices on at least one surface triangle",
    },
)

TRACKS = FormatSpec(
    name="tracks",
    version="2.0.0",  # 2.0: faces
    doc="Vertex trajectories on the locked graph, raw and spatial-coherence filtered.",
    datasets=(
        _d("time_s", ("frame",), "s", "float64", "frame times"),
        _d("raw/vertices", ("frame", "vertex", "xyz"), "mm", "float64",
           "cluster centroids per frame (previous position kept where absent)"),
        _d("scf/vertices", ("frame", "vertex", "xyz"), "mm", "float64",
           "vertices after spatial coherence filtering of u = x(t) - x(0)"),
        _d("present", ("frame", "vertex"), "1", "bool",
           "vertex had at least one valid member primitive in the frame"),
        _d("edges", ("edge", "endpoint"), "1", "int32", "locked edge list (graph artifact)"),
        _d("faces", ("face", "corner"), "1", "int32",
           "locked surface triangles (graph artifact)"),
        _d("cluster_ids", ("vertex",), "1", "int32", "cluster id of each vertex"),
    ),
)

_VARIANT_DATASETS = (
    ("vertex_displacement_mm", ("frame", "vertex"), "mm", "float64",
     "displacement magnitude ||x_k(t) - x_k(0)|| per vertex"),
    ("edge_stretch", ("frame", "edge"), "1", "float64", "edge stretch l_e(t) / l_e(0)"),
    ("edge_stress_mpa", ("frame", "edge"), "MPa", "float64",
     "signed Neo-Hookean stress proxy mu (lambda^2 - 1/lambda)"),
    ("displacement_median_mm", ("roi", "frame"), "mm", "float64",
     "median over ROI vertices of the displacement magnitude"),
    ("stress_median_mpa", ("roi", "frame"), "MPa", "float64",
     "median over ROI edges (both endpoints inside) of |sigma_e|"),
    ("max_median_displacement_mm", ("roi",), "mm", "float64",
     "temporal maximum of displacement_median_mm"),
    ("displacement_peak_frame", ("roi",), "1", "int64", "first frame of that maximum"),
    ("max_median_stress_mpa", ("roi",), "MPa", "float64", "temporal maximum of stress_median_mpa"),
    ("stress_peak_frame", ("roi",), "1", "int64", "first frame of that maximum"),
    ("whole_displacement_median_mm", ("frame",), "mm", "float64",
     "median displacement magnitude over all vertices"),
    ("whole_stress_median_mpa", ("frame",), "MPa", "float64", "median |sigma_e| over all edges"),
    ("principal_strains", ("frame", "face", "principal"), "1", "float64",
     "principal Green-Lagrange strains E1 >= E2 of each surface triangle"),
    ("area_ratio", ("frame", "face"), "1", "float64",
     "triangle area over its area at t = 0"),
    ("strain_median", ("roi", "frame"), "1", "float64",
     "median over ROI triangles (all three vertices inside) of E1; NaN: no triangle"),
    ("max_median_max_principal_strain", ("roi",), "1", "float64",
     "temporal maximum of strain_median (NaN: no triangle)"),
    ("strain_peak_frame", ("roi",), "1", "int64", "first frame of that maximum (-1: none)"),
    ("whole_strain_median", ("frame",), "1", "float64", "median E1 over all triangles"),
)

METRICS = FormatSpec(
    name="metrics",
    version="2.0.0",  # 2.0: surface strain
    doc="Edge stretch, stress proxy, surface strain and ROI summaries, for the raw and the "
        "SCF tracks.",
    datasets=(
        _d("time_s", ("frame",), "s", "float64", "frame times"),
        _d("edges", ("edge", "endpoint"), "1", "int32", "locked edge list"),
        _d("rest_positions", ("vertex", "xyz"), "mm", "float64", "vertex positions at t = 0"),
        _d("roi_names", ("roi",), "1", "str", "ROI short names"),
        _d("roi_labels", ("roi",), "1", "str", "ROI human-readable labels"),
        _d("roi_centers_mm", ("roi", "xyz"), "mm", "float64",
           "ROI sphere centres (a vertex set: its positions' centroid)"),
        _d("roi_radius_mm", ("roi",), "mm", "float64",
           "ROI sphere radii (a vertex set: the sphere about the centroid holding them)"),
        _d("roi_is_vertex_set", ("roi",), "1", "bool",
           "membership by listed vertices (vertices_mm) rather than by the sphere"),
        _d("roi_membership", ("roi", "vertex"), "1", "bool",
           "vertex in the ROI at t = 0 (inside the sphere, or listed)"),
        _d("roi_edge_counts", ("roi",), "1", "int64", "edges with both endpoints in the ROI"),
        _d("faces", ("face", "corner"), "1", "int32", "locked surface triangles"),
        _d("roi_face_counts", ("roi",), "1", "int64",
           "surface triangles with all three vertices in the ROI"),
    )
    + tuple(
        _d(f"{variant}/{name}", dims, unit, dtype, f"{doc} ({variant} tracks)")
        for variant in ("raw", "scf")
        for name, dims, unit, dtype, doc in _VARIANT_DATASETS
    ),
    attrs={
        "primary_variant": "tracks variant reported in the CSV tables (scf or raw)",
        "peak_frame": "whole-vessel peak frame: argmax of the primary variant's "
        "whole_displacement_median_mm",
        "onset_frame": "automatic pullback onset frame (only with onset.auto_onset; -1: "
        "none found)",
        "onset_s": "its time (s; NaN: none found)",
    },
)

SYNTHETIC_GT = FormatSpec(
    name="synthetic-gt",
    version="1.0.0",
    doc="Ground truth of a synthetic trial: deforming phantom mesh, material surface samples, "
        "beads, cameras and true silhouettes.",
    datasets=(
        _d("time_s", ("frame",), "s", "float64", "frame times (frame 0 undeformed)"),
        _d("mesh/vertices", ("frame", "vertex", "xyz"), "mm", "float64",
           "phantom surface mesh vertices per frame, world frame"),
        _d("mesh/faces", ("face", "corner"), "1", "int32", "triangles (outward-facing)"),
        _d("mesh/edges", ("edge", "endpoint"), "1", "int32", "unique mesh edges i < j"),
        _d("surface/points", ("frame", "sample", "xyz"), "mm", "float64",
           "dense area-uniform surface samples; the same material points in every frame"),
        _d("surface/face_index", ("sample",), "1", "int32", "face of each surface sample"),
        _d("surface/barycentric", ("sample", "corner"), "1", "float64",
           "barycentric coordinates of each sample in its face"),
        _d("beads/positions", ("frame", "bead", "xyz"), "mm", "float64",
           "bead centres per frame (attached to material points of the surface)"),
        _d("beads/colors", ("bead", "rgb"), "1", "float32", "bead albedo"),
        _d("landmarks/names", ("landmark",), "1", "str", "anatomical landmark names"),
        _d("landmarks/positions", ("landmark", "xyz"), "mm", "float64", "landmarks at rest"),
        _d("cameras/names", ("camera",), "1", "str", "camera names"),
        _d("cameras/K", ("camera", "row", "col"), "px", "float64", "intrinsic matrices"),
        _d("cameras/R_cam_world", ("camera", "row", "col"), "1", "float64",
           "world -> camera rotations (p_cam = R p_world + t)"),
        _d("cameras/t_cam_world", ("camera", "xyz"), "mm", "float64", "world -> camera translations"),
        _d("cameras/image_size", ("camera", "wh"), "px", "int32", "image width and height"),
        _d("silhouette_coverage", ("camera", "frame", "height", "width"), "1", "uint8",
           "fraction of a pixel's rays that hit the vessel, x 255 (true mask: >= 128)"),
    ),
    attrs={
        "condition": "bulk, pull, bench-cervical or bench-terminus",
        "magnitude_mm": "nominal deformation magnitude (mm)",
        "variant": "clean (black background) or benchtop (clutter, uneven light, noise)",
        "synthetic": "always true: this trial is synthetic",
        "deformation": "JSON description of the deformation field",
    },
)

FRAMES = FormatSpec(
    name="frames",
    version="1.0.0",
    doc="Decoded, synchronised, trimmed and downsampled frames of every camera view.",
    datasets=(
        _d("images", ("view", "frame", "height", "width", "rgb"), "1", "uint8",
           "RGB frames, chunked per frame"),
        _d("time_s", ("frame",), "s", "float64", "frame times, t = 0 at the trim start"),
        _d("view_names", ("view",), "1", "str", "camera name of each view"),
        _d("source_frame", ("view", "frame"), "1", "int64",
           "index of each frame in its view's decoded source stream (after sync offsets)"),
        _d("sync/offset_frames", ("view",), "1", "int64",
           "frames by which each view lags the reference view (0 without sync)"),
        _d("sync/event_frame", ("view",), "1", "int64",
           "source frame of the detected light-toggle event; -1 when not searched"),
        _d("sync/brightness", ("view", "source_frame"), "1", "float32",
           "mean frame brightness in [0, 1] over the sync search window (NaN past a "
           "view's end)", required=False),
    ),
    attrs={
        "source_layout": "composite, videos or images",
        "fps": "frame rate of the stored frames (Hz), after downsampling",
        "source_fps": "frame rate of the decoded source (Hz)",
        "synced": "whether the sync offsets were detected and applied",
    },
)

CALIBRATION = FormatSpec(
    name="calibration",
    version="1.2.0",
    doc="Calibrated cameras of one rig session: intrinsics, distortion and world -> camera "
        "extrinsics (world = the board at the reference pose, mm).",
    datasets=(
        _d("camera_names", ("camera",), "1", "str", "camera names"),
        _d("K", ("camera", "row", "col"), "px", "float64", "intrinsic matrices"),
        _d("dist", ("camera", "coefficient"), "1", "float64",
           "OpenCV distortion coefficients (k1, k2, p1, p2, k3, ...)"),
        _d("R_cam_world", ("camera", "row", "col"), "1", "float64",
           "world -> camera rotations (p_cam = R p_world + t)"),
        _d("t_cam_world", ("camera", "xyz"), "mm", "float64", "world -> camera translations"),
        _d("image_size", ("camera", "wh"), "px", "int32", "image width and height"),
        _d("rms_px", ("camera",), "px", "float64",
           "RMS reprojection error: sqrt(mean squared Euclidean corner distance) over all "
           "of the camera's board views"),
        _d("n_views", ("camera",), "1", "int32", "board views used per camera"),
        _d("intrinsics_group", ("camera",), "1", "int32",
           "cameras with equal values share one intrinsic model"),
        _d("corner_order", ("camera",), "1", "str",
           "order applied to the detected reference-view grid: identity, rot180, flip_lr "
           "or flip_ud"),
        _d("order_source", ("camera",), "1", "str",
           "how the order was resolved: marker, override, unique or prior (guessed)"),
        _d("board/corners", ("board_corner", "xyz"), "mm", "float64",
           "inner board corners in the board (world) frame, row-major"),
        _d("corners/detected", ("camera", "board_corner", "uv"), "px", "float64",
           "detected reference-view corners, in board order"),
        _d("corners/reprojected", ("camera", "board_corner", "uv"), "px", "float64",
           "board corners reprojected with the calibrated camera"),
        _d("detector", ("camera",), "1", "str",
           "corner detector that found the reference-view board (1.1)", required=False),
        _d("marker/centroid_uv", ("camera", "uv"), "px", "float64",
           "centroid of the orientation mark found in the reference view (NaN: none) (1.1)",
           required=False),
        _d("marker/corner_uv", ("camera", "uv"), "px", "float64",
           "outer board corner the mark was assigned to (NaN: none) (1.1)", required=False),
        _d("marker/outline_uv", ("outline_point", "uv"), "px", "float64",
           "points of the outlines of every blob the mark search found in the reference "
           "views, outline after outline (1.2)", required=False),
        _d("marker/outline_camera", ("outline",), "1", "int32",
           "camera index of each outline (1.2)", required=False),
        _d("marker/outline_points", ("outline",), "1", "int32",
           "number of points of each outline, consecutive in marker/outline_uv (1.2)",
           required=False),
        _d("marker/outline_chosen", ("outline",), "1", "bool",
           "True: a blob of the mark (at the assigned corner); False: a rival blob at "
           "another corner (1.2)", required=False),
        _d("views/camera", ("view",), "1", "int32",
           "camera index of every board view used (1.1)", required=False),
        _d("views/label", ("view",), "1", "str", "file (or video#frame) of every view (1.1)",
           required=False),
        _d("views/detector", ("view",), "1", "str",
           "corner detector that succeeded on every view (1.1)", required=False),
        _d("views/rms_px", ("view",), "px", "float64",
           "RMS reprojection error of every view (1.1)", required=False),
    ),
    attrs={
        "board": "JSON board description (type, inner corners, square size, the first "
                 "square's colour the rig was solved with, marker)",
        "intrinsics_mode": "shared or per-camera",
        "distortion_model": "name of the distortion model",
        "refined": "whether the joint least-squares refinement ran",
        "first_square_source": "inferred (from the marked or overridden views) or given (1.1)",
        "plausibility": "JSON list of the rig problems accepted explicitly; [] when "
                        "plausible (1.1)",
    },
)

MASKS = FormatSpec(
    name="masks",
    version="1.1.0",  # 1.1: optional occluded
    doc="Vessel masks of every view and frame, with a coverage report.",
    datasets=(
        _d("masks", ("view", "frame", "height", "width"), "1", "bool",
           "True on vessel pixels, chunked per frame"),
        _d("coverage", ("view", "frame"), "1", "float64", "mask fraction of the image"),
        _d("flicker", ("view", "frame"), "1", "bool",
           "sudden coverage change against the previous frame (re-prompt candidates)"),
        _d("occluded", ("view", "frame", "height", "width"), "1", "bool",
           "pixels where an occluder (strut, tool) may hide the vessel: unknown, neither "
           "vessel nor background; never a vessel pixel (1.1)", required=False),
        _d("view_names", ("view",), "1", "str", "camera name of each view"),
        _d("time_s", ("frame",), "s", "float64", "frame times (as in frames.h5)"),
    ),
    attrs={"backend": "threshold or sam2"},
)

VIEWS = FormatSpec(
    name="views",
    version="1.1.0",  # 1.1: optional occluded
    doc="Reconstruction-ready views: masked, undistorted, cropped (and resized) frames with "
        "the exactly adjusted pinhole cameras.",
    datasets=(
        _d("images", ("view", "frame", "height", "width", "rgb"), "1", "uint8",
           "RGB frames, non-vessel pixels black, chunked per frame"),
        _d("masks", ("view", "frame", "height", "width"), "1", "bool", "vessel masks"),
        _d("occluded", ("view", "frame", "height", "width"), "1", "bool",
           "pixels an occluder may hide the vessel in (from masks.h5; an output pixel is "
           "unknown when any of its source pixels is, unless it is a vessel pixel) (1.1)",
           required=False),
        _d("view_names", ("view",), "1", "str", "camera name of each view"),
        _d("time_s", ("frame",), "s", "float64", "frame times"),
        _d("K", ("view", "row", "col"), "px", "float64",
           "intrinsics of the cropped, resized view (pinhole, no distortion)"),
        _d("R_cam_world", ("view", "row", "col"), "1", "float64", "world -> camera rotations"),
        _d("t_cam_world", ("view", "xyz"), "mm", "float64", "world -> camera translations"),
        _d("image_size", ("view", "wh"), "px", "int32", "view width and height"),
        _d("crop_box", ("view", "box"), "px", "int32",
           "crop in the source image: x0, y0, width, height"),
    ),
    attrs={"undistorted": "whether lens distortion was removed before cropping"},
)

RECONSTRUCTION_PREVIEW = FormatSpec(
    name="reconstruction-preview",
    version="1.0.0",
    doc="What the reconstruction preview figure shows: the final model's render, the "
        "training target and the mask of every view at one frame, at the training resolution.",
    datasets=(
        _d("render", ("view", "height", "width", "rgb"), "1", "float32",
           "render of the trained model, RGB in [0, 1]"),
        _d("target", ("view", "height", "width", "rgb"), "1", "float32",
           "training image (masked view, resized), RGB in [0, 1]"),
        _d("mask", ("view", "height", "width"), "1", "bool",
           "vessel mask of the training image (the PSNR of the figure is over it)"),
        _d("view_names", ("view",), "1", "str", "camera name of each view"),
    ),
    attrs={"frame": "frame of views.h5 shown (the last training frame)",
           "preset": "reconstruction preset the model was trained with"},
)

FORMATS: dict[str, FormatSpec] = {
    spec.name: spec for spec in (TRAJECTORIES, CLUSTERS, GRAPH, TRACKS, METRICS, SYNTHETIC_GT,
                                    FRAMES, CALIBRATION, MASKS, VIEWS, RECONSTRUCTION_PREVIEW)
}


def get_format(name: str) -> FormatSpec:
    """Return the :class:`FormatSpec` called ``name``."""
    try:
        return FORMATS[name]
    except KeyError:
        raise KeyError(f"unknown artifact format {name!r}; known: {sorted(FORMATS)}") from None


def spec_markdown() -> str:
    """Markdown listing of every format (the generated part of ``docs/artifacts.md``)."""
    lines = []
    for spec in FORMATS.values():
        lines += [f"### `{spec.name}` (format-version {spec.version})", "", spec.doc, "",
                  "| dataset | dims | dtype | unit | required | description |",
                  "|---|---|---|---|---|---|"]
        for ds in spec.datasets:
            dims = " or ".join("(" + ", ".join(d) + ")" for d in ds.dims)
            lines.append(f"| `{ds.name}` | {dims} | {ds.dtype} | {ds.unit} | "
                         f"{'yes' if ds.required else 'no'} | {ds.doc} |")
        if spec.attrs:
            lines += ["", "Root attributes besides the common ones:", ""]
            lines += [f"- `{key}`: {doc}" for key, doc in spec.attrs.items()]
        lines.append("")
    return "\n".join(lines)



_BEGIN = "<!-- BEGIN GENERATED: spec_markdown() -->\n"
_END = "<!-- END GENERATED -->"


def update_artifact_docs(path) -> None:
    """Rewrite the generated section of ``docs/artifacts.md`` from the specs."""
    with open(path, encoding="utf-8") as fh:
        text = fh.read()
    start, stop = text.index(_BEGIN) + len(_BEGIN), text.index(_END)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text[:start] + spec_markdown() + text[stop:])
