"""Command-line interface: a thin face over the same stage functions the rules call.

Examples
--------
::

    vessel4d synthesize --condition pull --magnitude-mm 3 --frames 20 --scale 0.2 --out synth
    vessel4d example-tube --condition pull --magnitude-mm 2 --out tube.npy
    vessel4d import tube.npy --format npy-xyzrgb --fps 20 --out trajectories.h5
    vessel4d analyze trajectories.h5 --rois resources/rois/tube.yaml --out results/mytrial
    vessel4d inspect results/mytrial/metrics.h5
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vessel4d import __version__, stages
from vessel4d.runner import run_stage


def _example(args) -> None:
    run_stage(stages.make_example, args.out, condition=args.condition,
              magnitude_mm=args.magnitude_mm, n_frames=args.frames, seed=args.seed)


def _synthesize(args) -> None:
    options = dict(condition=args.condition, magnitude_mm=args.magnitude_mm,
                   n_frames=args.frames, scale=args.scale, seed=args.seed, fps=args.fps,
                   rig=args.rig, layout=args.layout, variant=args.variant)
    run_stage(stages.synthesize_trial, args.out, **options)


def _import(args) -> None:
    run_stage(stages.import_trajectories, args.source, args.out, source_format=args.format,
              mm_per_unit=args.mm_per_unit, fps=args.fps)


def analyze(trajectories, rois, out_dir, *, curation=None) -> None:
    """Run filter/cluster -> graph -> curate -> track -> metrics with the paper's defaults.

    Writes the same artifacts and tables as the workflow into ``out_dir``.
    """
    out = Path(out_dir)
    stages.cluster_trajectories(trajectories, out / "clusters.h5")
    stages.build_graph(trajectories, out / "clusters.h5", out / "graph.h5")
    stages.curate_graph(out / "graph.h5", out / "graph_curated.h5", curation=curation)
    stages.track_graph(trajectories, out / "clusters.h5", out / "graph_curated.h5",
                       out / "tracks.h5")
    stages.compute_metrics(out / "tracks.h5", rois, out / "metrics.h5", out / "metrics.csv",
                           out / "summary.csv")


def _analyze(args) -> None:
    run_stage(analyze, args.trajectories, args.rois, args.out, curation=args.curation)


def _inspect(args) -> None:
    from vessel4d.io.artifact import describe_artifact

    run_stage(lambda path: print(describe_artifact(path)), args.artifact)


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
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=_synthesize)

    p = sub.add_parser("import", help="import a reconstruction export as trajectories.h5")
    p.add_argument("source")
    p.add_argument("--format", required=True,
                   choices=("trajectories-h5", "ply-4dgs", "npy-xyzrgb"))
    p.add_argument("--mm-per-unit", type=float, default=1.0)
    p.add_argument("--fps", type=float)
    p.add_argument("--out", required=True)
    p.set_defaults(func=_import)

    p = sub.add_parser("analyze", help="graph, tracking and ROI metrics of a trajectories.h5")
    p.add_argument("trajectories")
    p.add_argument("--rois", required=True)
    p.add_argument("--curation")
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=_analyze)

    p = sub.add_parser("inspect", help="print an artifact's format, params and datasets")
    p.add_argument("artifact")
    p.set_defaults(func=_inspect)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    args.func(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
