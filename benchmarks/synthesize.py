"""Time the generation of one synthetic trial (the issue's target: 9 cameras x 20
frames at scale 0.2 in under a minute on 2 cores).

Run::

    python benchmarks/synthesize.py                # 9 cameras, 20 frames, scale 0.2
    python benchmarks/synthesize.py --frames 20 --scale 0.2 --supersample 3

Prints the phantom build, the rendering loop and the total, and as the last line
``seconds_per_trial: X``.
"""

from __future__ import annotations

import argparse
import tempfile
import time

from vessel4d.synthetic import phantom
from vessel4d.synthetic.generate import SynthesisConfig, synthesize


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--condition", default="pull")
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--scale", type=float, default=0.2)
    parser.add_argument("--supersample", type=int, default=SynthesisConfig.supersample)
    parser.add_argument("--layout", default="cameras", choices=("cameras", "composite"))
    args = parser.parse_args(argv)

    start = time.perf_counter()
    mesh = phantom.build_phantom()
    build = time.perf_counter() - start
    config = SynthesisConfig(condition=args.condition, n_frames=args.frames, scale=args.scale,
                             supersample=args.supersample, layout=args.layout)
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        synthesize(tmp, config, progress=False)
        total = time.perf_counter() - start
    print(f"phantom: {len(mesh.vertices)} vertices, {len(mesh.faces)} faces, built in {build:.2f} s")
    print(f"trial: {args.condition}, 9 cameras x {args.frames} frames, scale {args.scale}, "
          f"{args.supersample}x{args.supersample} rays per pixel, layout {args.layout}")
    print(f"generation (phantom cached): {total:.1f} s, "
          f"{total / (9 * args.frames) * 1000:.0f} ms per view")
    print(f"seconds_per_trial: {total + build:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
