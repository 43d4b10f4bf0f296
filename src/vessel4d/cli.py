"""Command-line interface: a thin face over the same stage functions the rules call.

Examples
--------
::

    vessel4d synthesize --condition pull --magnitude-mm 3 --frames 20 --scale 0.2 --out synth
    vessel4d example-tube --condition pull --magnitude-mm 2 --out tube.npy
    vessel4d import tube.npy --format npy-xyzrgb --fps 20 --out trajectories.h5
    vessel4d analyze trajectories.h5 --rois resources/rois/tube.yaml --out results/mytrial
    vessel4d inspect results/mytrial/metrics.h5
    vessel4d calibrate --images cam1=calib/cam1.png cam2=calib/cam2.png ... --board 7x5 \
        --square-mm 7.74375 --marker blue --out calibration.h5
    vessel4d ingest recording/ --start-s 0.3 --out frames.h5
    vessel4d segment frames.h5 --out masks.h5
    vessel4d views frames.h5 masks.h5 calibration.h5 --size-px 1200 --out views.h5
    vessel4d export-vtk tube_pull                # ParaView time series
    vessel4d curate tube_pull --port 8080        # browser editor: docs/editor.md
    vessel4d rois tube_pull
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vessel4d import __version__, stages
from vessel4d.calibrate.settings import CalibrationSettings
from vessel4d.errors import InputError
from vessel4d.runner import run_stage
from vessel4d.settings import ANALYSIS_SECTIONS, add_arguments, from_arguments, section_class


def _example(args) -> None:
    run_stage(stages.make_example, args.out, condition=args.condition,
              magnitude_mm=args.magnitude_mm, n_frames=args.frames, seed=args.seed)


def _synthesize(args) -> None:
    options = dict(condition=args.condition, magnitude_mm=args.magnitude_mm,
                   n_frames=args.frames, scale=args.scale, seed=args.seed, fps=args.fps,
                   rig=args.rig, layout=args.layout, variant=args.variant,
                   lead_in_frames=args.lead_in_frames, calibration_scale=args.calibration_scale,
                   board_marker=None if args.board_marker == "none" else args.board_marker)
    run_stage(stages.synthesize_trial, args.out, **options)
    # Drawn from the written trial, as the workflow's synthetic_previews job draws them.
    from vessel4d.synthetic.figures import synthetic_previews

    out = Path(args.out)
    run_stage(synthetic_previews, out / "gt.h5", out / "recording", out / "rois.yaml",
              out / "preview_views.png", out / "preview_deformation.png")


def _import(args) -> None:
    run_stage(stages.import_trajectories, args.source, args.out, source_format=args.format,
              mm_per_unit=args.mm_per_unit, fps=args.fps, export_record=args.export_record)


def _analysis_settings():
    """(config section, settings dataclass) of the analysis stages, in pipeline order."""
    return [(section, section_class(section)) for section in ANALYSIS_SECTIONS]


def analyze(trajectories, rois, out_dir, *, curation=None, primary_variant="scf",
            **settings) -> None:
    """Run filter/cluster -> graph -> curate -> track -> metrics.

    Writes the same artifacts and tables as the workflow into ``out_dir``. ``settings``
    are fields of the analysis settings dataclasses (:data:`vessel4d.settings.ANALYSIS_SECTIONS`;
    the paper's values where not given), e.g. ``alpha=0.2``.
    """
    import dataclasses

    chosen = {}
    for section, cls in _analysis_settings():
        names = {f.name for f in dataclasses.fields(cls)}
        chosen[section] = dataclasses.asdict(cls(**{k: v for k, v in settings.items()
                                                   if k in names}))
    unknown = set(settings) - {k for values in chosen.values() for k in values}
    if unknown:
        raise TypeError(f"analyze: unknown settings {sorted(unknown)}")
    # Every input file is checked before the first stage: a typo in the ROI or curation
    # file must not cost the whole chain.
    from vessel4d.io import open_artifact
    from vessel4d.io.regions import read_curation, read_rois

    with open_artifact(trajectories, "trajectories"):
        pass
    read_rois(rois)
    if curation:
        read_curation(curation)
    out = Path(out_dir)
    stages.cluster_trajectories(trajectories, out / "clusters.h5", **chosen["filter"],
                                **chosen["cluster"])
    stages.build_graph(trajectories, out / "clusters.h5", out / "graph.h5", **chosen["graph"])
    stages.curate_graph(out / "graph.h5", out / "graph_curated.h5", curation=curation)
    stages.track_graph(trajectories, out / "clusters.h5", out / "graph_curated.h5",
                       out / "tracks.h5", **chosen["coherence"])
    stages.compute_metrics(out / "tracks.h5", rois, out / "metrics.h5", out / "metrics.csv",
                           out / "summary.csv", primary_variant=primary_variant,
                           **chosen["stress"], **chosen["onset"])


def _analyze(args) -> None:
    settings = {}
    for _, cls in _analysis_settings():
        settings.update(from_arguments(args, cls))
    run_stage(analyze, args.trajectories, args.rois, args.out, curation=args.curation,
              primary_variant=args.primary_variant, **settings)


def _inspect(args) -> None:
    from vessel4d.io.artifact import describe_artifact

    run_stage(lambda path: print(describe_artifact(path)), args.artifact)


def _docs(args) -> None:
    from vessel4d import docs

    def regenerate(root):
        changed = docs.generate(root)
        for path in changed:
            print(f"vessel4d docs: rewrote {path}")
        if not changed:
            print("vessel4d docs: every generated block is up to date")
        stale = docs.stale_blocks(root)
        for line in stale:
            print(f"vessel4d docs: still older than its code: {line}")
        if stale:
            raise SystemExit(1)

    run_stage(regenerate, args.root)


def _key_values(items, what: str) -> dict[str, str]:
    """['cam1=a.png', ...] -> {'cam1': 'a.png'}; a malformed item is a usage error."""
    pairs = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        if not sep or not key or not value:
            raise SystemExit(f"vessel4d: {what} entry {item!r} is not NAME=VALUE")
        if key in pairs:
            raise SystemExit(f"vessel4d: {what} names {key!r} twice")
        pairs[key] = value
    return pairs


def _calibrate(args) -> None:
    from vessel4d.calibrate import calibrate_folder, calibrate_session

    if bool(args.images) == bool(args.folder):
        raise SystemExit("vessel4d calibrate: give either --images CAM=PATH ... or --folder DIR")
    options = dict(from_arguments(args, CalibrationSettings), marker=args.marker,
                   order_overrides=_key_values(args.order, "--order"))
    out = Path(args.out)
    images = args.folder or _key_values(args.images, "--images")
    report = dict(report_csv=Path(args.report_dir) / "cameras.csv") if args.report_dir else {}
    if args.folder:
        run_stage(calibrate_folder, images, out, **options, **report)
    else:
        run_stage(calibrate_session, images, out, **options, **report)
    if args.report_dir:
        # The figures are drawn from the written calibration, as the workflow's
        # calibration_report job draws them.
        from vessel4d.calibrate.report import calibration_figures

        folder = Path(args.report_dir)
        run_stage(calibration_figures, out, images, corners_figure=folder / "corners.png",
                  rig_figure=folder / "rig.png")


def _ingest(args) -> None:
    from vessel4d.ingest import ingest_recording

    cameras = _key_values(args.camera, "--camera")
    source = cameras if cameras else args.source
    if bool(cameras) == bool(args.source):
        raise SystemExit("vessel4d ingest: give either SOURCE or --camera CAM=PATH ...")
    run_stage(ingest_recording, source, args.out, grid=tuple(args.grid), tile_px=args.tile_px,
              fps=args.fps, start_s=args.start_s, end_s=args.end_s, stride=args.stride,
              target_frames=args.target_frames, target_total_frames=args.target_total_frames,
              sync=not args.no_sync, sync_window_s=args.sync_window_s,
              reference_camera=args.reference_camera)


def _segment(args) -> None:
    from vessel4d.segment import segment_frames

    from vessel4d.segment.report import coverage_figure

    stem = Path(args.out).with_suffix("")
    run_stage(segment_frames, args.frames, args.out, backend=args.backend,
              threshold_preset=args.preset, checkpoint=args.checkpoint,
              model_config=args.model_config, prompts=args.prompts, device=args.device,
              report_csv=f"{stem}_coverage.csv")
    run_stage(coverage_figure, args.out, f"{stem}_coverage.png")


def _views(args) -> None:
    from vessel4d.views import prepare_views

    run_stage(prepare_views, args.frames, args.masks, args.calibration, args.out,
              size_px=args.size_px, resize_px=args.resize_px, undistort=not args.no_undistort)


def _reconstruct(args) -> None:
    import json

    from vessel4d.reconstruct.stage import reconstruct_trial

    report = {}
    if args.report_dir:
        folder = Path(args.report_dir)
        report = dict(log_csv=folder / "training_log.csv", psnr_csv=folder / "psnr.csv",
                      preview=folder / "preview.h5")
    try:
        overrides = json.loads(args.set) if args.set else None
    except json.JSONDecodeError as exc:
        raise SystemExit(f"vessel4d reconstruct: --set is not JSON ({exc})") from None
    run_stage(reconstruct_trial, args.views, args.out, preset=args.preset, overrides=overrides,
              checkpoint_dir=args.checkpoint_dir, **report)
    if args.report_dir:
        # Drawn from preview.h5, as the workflow's reconstruction_preview job draws it.
        from vessel4d.reconstruct.preview import reconstruction_preview

        run_stage(reconstruction_preview, report["preview"], folder / "preview.png")


def _export_dnerf(args) -> None:
    from vessel4d.reconstruct.init import hull_points_from_views
    from vessel4d.reconstruct.interop import export_dnerf

    def export_dnerf_with_hull(views, out, **options):
        """The export, with frame 0's visual hull as fused.ply when asked for."""
        init_points = (hull_points_from_views(views, n_points=args.fused_points)
                       if args.fused_ply else None)
        return export_dnerf(views, out, init_points=init_points, **options)

    run_stage(export_dnerf_with_hull, args.views, args.out, test_views=tuple(args.test_views),
              scale_mm_per_unit=args.mm_per_unit)


def _export_vtk(args) -> None:
    from vessel4d.study import trial_files

    try:
        files = trial_files(args.trial, workdir=args.workdir, configfile=args.configfile)
    except InputError as exc:
        raise SystemExit(f"vessel4d export-vtk: {exc}") from None
    out = Path(args.out) if args.out else files.trial_dir
    inputs = [files.artifact(name) for name in
              ("tracks.h5", "metrics.h5", "trajectories.h5", "clusters.h5")]
    missing = [str(path) for path in inputs if not path.is_file()]
    if missing:
        raise SystemExit(f"vessel4d export-vtk: {', '.join(missing)} not found; run snakemake "
                         f"for trial {args.trial!r} first")
    run_stage(stages.export_paraview, *inputs, out / "paraview", out / "clusters_t0.ply",
              variant=args.variant)
    print(f"wrote {out / 'paraview' / 'graph.pvd'} (the graph), "
          f"{out / 'paraview' / 'surface' / 'surface.pvd'} (its triangles with the surface "
          f"strain; open them in ParaView) and {out / 'clusters_t0.ply'}")


def _editor(args) -> None:
    """Serve the curation or ROI editor of a trial until Ctrl+C (viser is optional)."""
    import time

    try:
        from vessel4d.editor.curate_ui import open_curation_editor
        from vessel4d.editor.rois_ui import open_roi_editor
    except ImportError as exc:
        raise SystemExit(f"vessel4d {args.command}: the editor needs viser "
                         f"(pip install 'vessel4d[editor]'): {exc}") from None
    opener = open_curation_editor if args.command == "curate" else open_roi_editor
    editor = None

    def open_editor():
        nonlocal editor
        editor = opener(args.trial, workdir=args.workdir, configfile=args.configfile,
                        host=args.host, port=args.port)

    run_stage(open_editor)
    port = editor.server.get_port()
    print(f"vessel4d {args.command}: editing trial {args.trial!r}; open {editor.url}\n"
          f"  from another machine: ssh -L {port}:localhost:{port} <this host>, then open "
          f"http://localhost:{port}\n  Ctrl+C stops the editor (save first).", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        editor.stop()


def _editor_parser(sub, name: str, help_text: str) -> None:
    p = sub.add_parser(name, help=help_text)
    p.add_argument("trial", help="a row of the study's trial sheet")
    p.add_argument("--workdir", default=".", help="the workflow directory (default: .)")
    p.add_argument("--configfile", default="config/config.yaml",
                   help="study config relative to --workdir; its 'trials' key names the sheet")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1: this machine only; use SSH "
                        "port forwarding from elsewhere)")
    p.add_argument("--port", type=int, default=8080)
    p.set_defaults(func=_editor)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vessel4d", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"vessel4d {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("example-tube", help="write the bundled deforming-tube example (.npy)")
    p.add_argument("--condition", choices=("pull", "bulk"), default="pull")
    p.add_argument("--magnitude-mm", type=float, default=2.0)
    p.add_argument("--frames", type=int, default=12)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    p.set_defaults(func=_example)

    p = sub.add_parser("synthesize", help="generate a synthetic ICA/MCA trial with ground truth")
    p.add_argument("--condition", required=True,
                   choices=("bulk", "pull", "bench-cervical", "bench-terminus"))
    p.add_argument("--magnitude-mm", type=float, help="default: 14 (bulk), 3 (pull), "
                   "4 (bench-cervical), 1.5 (bench-terminus)")
    p.add_argument("--frames", type=int, default=20)
    p.add_argument("--scale", type=float, default=0.2, help="resolution scale of 1360 px views")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--fps", type=float, default=20.0)
    p.add_argument("--rig", choices=("paper", "ring"), default="paper")
    p.add_argument("--layout", choices=("cameras", "composite"), default="cameras")
    p.add_argument("--variant", choices=("clean", "benchtop"),
                   help="default: benchtop for bench-* conditions, clean otherwise")
    p.add_argument("--lead-in-frames", type=int, default=0,
                   help="light-off/on frames before frame 0 (a sync event)")
    p.add_argument("--calibration-scale", type=float, default=1.0,
                   help="resolution scale of the chessboard stills (default: full resolution)")
    p.add_argument("--board-marker", default="blue",
                   help="colour of the board's orientation dot, or 'none'")
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=_synthesize)

    p = sub.add_parser("import", help="import a reconstruction export as trajectories.h5")
    p.add_argument("source")
    p.add_argument("--format", required=True,
                   choices=("trajectories-h5", "ply-4dgs", "npy-xyzrgb"))
    p.add_argument("--mm-per-unit", type=float,
                   help="millimetres per source unit (default 1, or the export record's)")
    p.add_argument("--fps", type=float, help="frame rate of the exported frames (Hz)")
    p.add_argument("--export-record", metavar="PATH",
                   help="ply-4dgs: the vessel4d_export.yaml (or folder) of the export-dnerf "
                        "the model was trained on; gives the frame times and the scale")
    p.add_argument("--out", required=True)
    p.set_defaults(func=_import)

    p = sub.add_parser("analyze", help="graph, tracking and ROI metrics of a trajectories.h5")
    p.add_argument("trajectories")
    p.add_argument("--rois", required=True)
    p.add_argument("--curation")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--primary-variant", choices=("scf", "raw"), default="scf",
                   help="which tracks the CSV tables report (default: scf)")
    for section, cls in _analysis_settings():
        add_arguments(p, cls, title=f"{section} (config section {section!r})")
    p.set_defaults(func=_analyze)

    p = sub.add_parser("calibrate", help="calibrate a camera rig from chessboard stills or videos")
    p.add_argument("--images", nargs="+", metavar="CAM=PATH",
                   help="per camera: an image, a folder of images (first = reference pose) "
                        "or a video")
    p.add_argument("--folder", help="instead of --images: a folder of <camera>.<ext> images or "
                                    "videos, or <camera>/ image folders")
    p.add_argument("--marker", help="colour of the orientation dot (blue, red, green, ...)")
    p.add_argument("--order", nargs="+", metavar="CAM=ORDER",
                   help="explicit corner order per camera: identity, rot180, flip_lr, flip_ud")
    add_arguments(p, CalibrationSettings, title="board and solver (config section "
                  "'calibration'; the paper's board by default)")
    p.add_argument("--report-dir", help="write corners.png, rig.png and cameras.csv here")
    p.add_argument("--out", required=True, help="calibration.h5")
    p.set_defaults(func=_calibrate)

    p = sub.add_parser("ingest", help="decode, sync, trim and downsample a recording")
    p.add_argument("source", nargs="?", help="recording folder (with recording.yaml, or one image "
                   "folder or video per camera) or composite video")
    p.add_argument("--camera", nargs="+", metavar="CAM=PATH",
                   help="instead of SOURCE: one video or image folder per camera")
    p.add_argument("--grid", type=int, nargs=2, default=(3, 3), metavar=("ROWS", "COLS"))
    p.add_argument("--tile-px", type=int)
    p.add_argument("--fps", type=float, help="source frame rate (required for image folders)")
    p.add_argument("--start-s", type=float, default=0.0)
    p.add_argument("--end-s", type=float)
    p.add_argument("--stride", type=int)
    p.add_argument("--target-frames", type=int, help="about this many frames per view")
    p.add_argument("--target-total-frames", type=int,
                   help="about this many frames over all views (paper: ~1000)")
    p.add_argument("--no-sync", action="store_true", help="do not align on the light toggle")
    p.add_argument("--sync-window-s", type=float)
    p.add_argument("--reference-camera")
    p.add_argument("--out", required=True, help="frames.h5")
    p.set_defaults(func=_ingest)

    p = sub.add_parser("segment", help="vessel masks of every view and frame")
    p.add_argument("frames")
    p.add_argument("--backend", choices=("threshold", "sam2"), default="threshold")
    p.add_argument("--preset", choices=("black-background", "uv-benchtop"),
                   default="black-background", help="threshold parameter preset")
    p.add_argument("--checkpoint", help="SAM2 checkpoint (.pt)")
    p.add_argument("--model-config", default="configs/sam2.1/sam2.1_hiera_l.yaml",
                   help="sam2 config matching the checkpoint (paper: Hiera-L)")
    p.add_argument("--prompts", help="SAM2 prompt file (YAML)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--out", required=True, help="masks.h5 (coverage CSV/PNG written beside it)")
    p.set_defaults(func=_segment)

    p = sub.add_parser("views", help="masked, cropped views with exactly adjusted cameras")
    p.add_argument("frames")
    p.add_argument("masks")
    p.add_argument("calibration")
    p.add_argument("--size-px", type=int, default=1200, help="crop side in calibration pixels")
    p.add_argument("--resize-px", type=int)
    p.add_argument("--no-undistort", action="store_true")
    p.add_argument("--out", required=True, help="views.h5")
    p.set_defaults(func=_views)

    p = sub.add_parser("reconstruct", help="4DGS reconstruction of views.h5 into trajectories.h5 "
                                          "(accuracy: docs/reconstruction.md)")
    p.add_argument("views")
    p.add_argument("--preset", choices=("cpu-demo", "paper"), default="cpu-demo")
    p.add_argument("--set", help='JSON overrides, e.g. \'{"fine_iterations": 3000}\'')
    p.add_argument("--checkpoint-dir", help="resume from / checkpoint to this folder")
    p.add_argument("--report-dir",
                   help="write training_log.csv, psnr.csv, preview.h5 and preview.png here")
    p.add_argument("--out", required=True, help="trajectories.h5")
    p.set_defaults(func=_reconstruct)

    p = sub.add_parser("export-dnerf", help="views.h5 as a D-NeRF/Blender dataset for the "
                                           "reference 4DGaussians implementation")
    p.add_argument("views")
    p.add_argument("--test-views", nargs="+", default=["cam5"])
    p.add_argument("--mm-per-unit", type=float, default=50.0,
                   help="scene units of the export (import the PLYs back with the same value)")
    p.add_argument("--fused-ply", action="store_true",
                   help="also write fused.ply, points on the visual hull of frame 0's masks, "
                        "which the reference trains from instead of random points")
    p.add_argument("--fused-points", type=int, default=20_000,
                   help="number of fused.ply points (default 20000)")
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=_export_dnerf)

    p = sub.add_parser("inspect", help="print an artifact's format, params and datasets")
    p.add_argument("artifact")
    p.set_defaults(func=_inspect)

    p = sub.add_parser("export-vtk", help="a trial's tracked graph as a ParaView time series "
                                          "(.pvd + .vtp) and its t = 0 cluster cloud (.ply)")
    p.add_argument("trial", help="a row of the study's trial sheet (analysed by snakemake)")
    p.add_argument("--workdir", default=".", help="the workflow directory (default: .)")
    p.add_argument("--configfile", default="config/config.yaml",
                   help="study config relative to --workdir; its 'trials' key names the sheet")
    p.add_argument("--variant", choices=("scf", "raw"), default="scf", help="which tracks")
    p.add_argument("--out", help="folder for paraview/ and clusters_t0.ply "
                                 "(default: <results>/trials/TRIAL, where the workflow puts them)")
    p.set_defaults(func=_export_vtk)

    p = sub.add_parser("docs", help="rewrite the documented results (README.md, docs/) from "
                                    "results/ (vessel4d.docs)")
    p.add_argument("--root", default=".", help="the repository root (default: .)")
    p.set_defaults(func=_docs)

    _editor_parser(sub, "curate", "browser editor of a trial's curation file (t = 0 graph; "
                                  "docs/editor.md)")
    _editor_parser(sub, "rois", "browser editor of a trial's ROI file (docs/editor.md)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except (FileExistsError, IsADirectoryError, NotADirectoryError, PermissionError) as exc:
        # A bad --out (a file where a folder is needed, a folder where a file is, no
        # permission) is the user's path, not a bug: one line naming it, no traceback.
        target = exc.filename2 if isinstance(exc, IsADirectoryError) and exc.filename2 \
            else exc.filename
        hint = {FileExistsError: "a file is in the way of a folder the output needs",
                IsADirectoryError: "a folder is where the output file should go",
                NotADirectoryError: "a file is in the way of a folder the output needs",
                PermissionError: "no permission"}[type(exc)]
        print(f"vessel4d {args.command}: cannot write {target}: {hint} ({exc.strerror})",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
