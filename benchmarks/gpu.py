"""One synthetic trial through the ``paper`` preset on a CUDA GPU: time per iteration,
total time and the trial's validation row (for when a GPU is at hand).

Run, in the repository root of a checkout installed with the ``gpu`` extra::

    python benchmarks/gpu.py                          # config/paper.yaml, synth_pull_3mm
    python benchmarks/gpu.py --frames 40 --scale 0.5  # a smaller trial
    python benchmarks/gpu.py --cpu-check              # this script on a CPU (cpu-demo)

It runs the workflow itself (``snakemake --configfile config/paper.yaml`` plus an
overlay restricted to one trial, results under ``results/gpu_bench``): first the front
(synthesis, calibration, ingest, segmentation, views), timed on its own, then the
reconstruction and the analysis up to ``validation/<trial>.csv``. Before that it runs
the GPU tests (``pytest -m gpu``: the torch-vs-gsplat agreement) unless ``--no-tests``.
The reconstruction's own time is the ``reconstruct_trial finished in X s`` line of its
log; per iteration is that over the coarse plus fine iterations. The last line is
``seconds_per_trial: X`` (the reconstruction). The paper reports about 20 min per trial
on an RTX 4070 Ti; the goal of this project on one H100 is 5 min or less.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import subprocess
import sys
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
RESULTS = "results/gpu_bench"
#: --cpu-check: the default study's trial (its synthetic settings, the cpu-demo preset),
#: so that the whole script, analysis and validation included, runs on a CPU in minutes.
#: (A shorter trial does not do: with 4 frames the cpu-demo fit left an ROI without a
#: graph edge, and the analysis refused it.)
CPU_CHECK_SYNTHETIC = {"n_frames": 20, "scale": 0.2, "supersample": 3}

def _sheet_row(trial: str) -> tuple[str, str]:
    """The header and ``trial``'s row of the default study's sheet."""
    lines = [line for line in (REPO / "config" / "trials.tsv").read_text().splitlines()
             if line and not line.startswith("#")]
    rows = [line for line in lines[1:] if line.split("\t")[0] == trial]
    if not rows:
        names = [line.split("\t")[0] for line in lines[1:]]
        raise SystemExit(f"benchmarks/gpu.py: no trial {trial!r} in config/trials.tsv; "
                         f"trials: {names}")
    return lines[0], rows[0]


def _overlay(args) -> Path:
    """The config overlay (and its one-trial sheet) merged over config/paper.yaml."""
    header, row = _sheet_row(args.trial)
    # The synthetic rig's chessboard stills are rendered with synth_pull_3mm.
    rows = [row] if args.trial == "synth_pull_3mm" else [_sheet_row("synth_pull_3mm")[1], row]
    folder = REPO / RESULTS
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "trials.tsv").write_text("\n".join([header, *rows]) + "\n")
    synthetic = dict(CPU_CHECK_SYNTHETIC) if args.cpu_check else {}
    if args.frames is not None:
        synthetic["n_frames"] = args.frames
    if args.scale is not None:
        synthetic["scale"] = args.scale
    reconstruction = {"overrides": json.loads(args.set) if args.set else {}}
    if args.cpu_check:
        # paper.yaml's backend, device and threads give way to cpu-demo's.
        reconstruction = {"preset": "cpu-demo", "overrides": {
            "backend": "torch", "device": "cpu", "threads": 1, **reconstruction["overrides"]}}
    config = {"results": RESULTS, "trials": f"{RESULTS}/trials.tsv",
              "reconstruction": reconstruction}
    if synthetic:
        config["synthetic"] = synthetic
    if args.cpu_check:
        config["ingest"] = {"target_total_frames": None}
    path = folder / "overlay.yaml"
    path.write_text(yaml.safe_dump(config, sort_keys=True))
    return path


def _snakemake(overlay: Path, target: str, cores: int) -> float:
    start = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", "snakemake", "--cores", str(cores),
                          "--configfile", "config/paper.yaml", str(overlay.relative_to(REPO)),
                          "--", target], cwd=REPO)
    if run.returncode:
        raise SystemExit(f"benchmarks/gpu.py: snakemake failed (exit {run.returncode}) on "
                         f"the way to {target}; its error is above, the job logs are in "
                         f"{RESULTS}/logs/")
    return time.perf_counter() - start


def _reconstruction_seconds(trial: str) -> float:
    log = (REPO / RESULTS / "logs" / trial / "reconstruct.log").read_text()
    found = re.findall(r"reconstruct_trial finished in ([0-9.]+) s", log)
    if not found:
        raise SystemExit(f"benchmarks/gpu.py: {RESULTS}/logs/{trial}/reconstruct.log has no "
                         "'reconstruct_trial finished' line")
    return float(found[-1])


def _iterations(trial: str) -> int:
    path = REPO / RESULTS / "trials" / trial / "reconstruction" / "training_log.csv"
    with path.open() as fh:
        return sum(1 for _ in csv.DictReader(fh))


def _device() -> str:
    import torch

    if not torch.cuda.is_available():
        return f"no CUDA device (torch {torch.__version__})"
    try:
        import gsplat

        version = gsplat.__version__
    except Exception as exc:  # reported, not fatal: the run itself will say what fails
        version = f"not importable ({exc})"
    return f"{torch.cuda.get_device_name(0)}, torch {torch.__version__}, gsplat {version}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trial", default="synth_pull_3mm",
                        help="a synthetic trial of config/trials.tsv (default synth_pull_3mm)")
    parser.add_argument("--frames", type=int, help="synthetic frames (paper.yaml: 111)")
    parser.add_argument("--scale", type=float, help="view resolution scale (paper.yaml: 1.0)")
    parser.add_argument("--set", help="JSON reconstruction overrides over paper.yaml's")
    parser.add_argument("--cores", type=int, default=16)
    parser.add_argument("--cpu-check", action="store_true",
                        help="the default study's trial and cpu-demo preset: checks this "
                             "script on a CPU, measures nothing of the GPU")
    parser.add_argument("--no-tests", action="store_true", help="skip pytest -m gpu")
    args = parser.parse_args(argv)

    print(f"device: {_device()}", flush=True)
    if not args.no_tests and not args.cpu_check:
        tests = subprocess.run([sys.executable, "-m", "pytest", "-m", "gpu", "-p",
                                "no:cacheprovider", "-q", "-rs", "tests/"], cwd=REPO)
        print(f"gpu tests: exit {tests.returncode}", flush=True)
    overlay = _overlay(args)
    front = _snakemake(overlay, f"{RESULTS}/trials/{args.trial}/views.h5", args.cores)
    rest = _snakemake(overlay, f"{RESULTS}/validation/{args.trial}.csv", args.cores)
    seconds = _reconstruction_seconds(args.trial)
    iterations = _iterations(args.trial)
    print(f"front (synthesis to views): {front:.1f} s")
    print(f"reconstruction + analysis + validation: {rest:.1f} s")
    print(f"reconstruction: {iterations} iterations, {seconds:.1f} s, "
          f"{1000 * seconds / iterations:.1f} ms per iteration")
    with (REPO / RESULTS / "validation" / f"{args.trial}.csv").open() as fh:
        for row in csv.DictReader(fh):
            print("validation: " + ", ".join(f"{k}={v}" for k, v in row.items()))
    print(f"seconds_per_trial: {seconds:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
