"""Throughput of ``grefit process`` on a 640x480 stereo clip, per stage.

Synthesises a clip with the default rig (``grefit synth``; cached in
``out/bench_clip`` unless ``--fresh``; a ``--clip`` folder of yours is timed
if it holds ``--frames`` frames of ``--seed`` and written over only with
``--fresh``), then measures

* decode : both videos decoded and converted to RGB, nothing else;
* process: decode (in its thread) + detect + stereo + PSOM, as ``grefit
  process`` runs them without ``--render``, wall clock;
* per stage: the seconds each stage spent (decode overlaps the others);
* render : the reconstruction view of ``--render``, per frame.

It prints a table (or ``--json``) with frames per second, milliseconds per
frame, and the ratio of the process time to decoding alone.

    .venv/bin/python tools/bench_pipeline.py [--frames 300] [--detector cnn|llm|labels] [--batch 32]
                                             [--refine N] [--stereo tips|fused|template] [--no-right-check] [--json]

``--detector labels`` feeds the clip's true tip pixels (no detector cost).
The detect stage holds the detection in both views: with ``--stereo tips``
(the default) the full detector on each, with ``--stereo template`` the
right-view check's quick passes on the right images (unless
``--no-right-check``); ``--refine N`` adds the refinement stage.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from grefit.cli import bounded_omp_spin  # noqa: E402  (torch's OpenMP spin limit, as `grefit process` sets it)

bounded_omp_spin()


#: what a clip folder holds (``grefit synth``'s outputs that the benchmark reads)
CLIP_FILES = ("left.mp4", "right.mp4", "rig.yaml", "labels.json")


def make_clip(folder, frames, seed, fresh, own=True):
    """The clip to time: reused if ``folder`` holds one of ``frames`` frames and ``seed``, else synthesised there.

    ``own``: ``folder`` is the tool's cache (``out/bench_clip``), which it
    replaces freely.  Any other folder that already holds files is replaced
    only with ``fresh``: a ``--clip`` of the user's is never written over.
    """
    from grefit.commands import synth as synth_cmd

    folder = Path(folder)
    doc = folder / "labels.json"
    held = None
    if doc.exists():
        try:
            held = json.loads(doc.read_text())
        except (OSError, ValueError):
            held = {}
        held = held if isinstance(held, dict) else {}
        lacking = [name for name in CLIP_FILES if not (folder / name).is_file()]
        if not fresh and held.get("n_frames") == frames and held.get("seed") == seed:
            if not lacking:
                return folder
            if not own:  # its labels match but the clip is not all there (it crashed on the missing rig.yaml)
                print(f"bench_pipeline.py: error: --clip {folder} lacks {', '.join(lacking)}: pass --fresh to "
                      "synthesise the clip over it", file=sys.stderr)
                sys.exit(2)
    if not (own or fresh) and folder.is_dir() and any(folder.iterdir()):
        what = (f"a clip of {held.get('n_frames')} frames, seed {held.get('seed')}" if held else "other files")
        print(f"bench_pipeline.py: error: --clip {folder} holds {what}, not {frames} frames of seed {seed}: "
              f"pass --frames and --seed to match it, or --fresh to synthesise over it", file=sys.stderr)
        sys.exit(2)
    with contextlib.redirect_stdout(sys.stderr):  # synth's "wrote ..." line: stdout holds only the table or --json
        synth_cmd.run(argparse.Namespace(out_dir=str(folder), frames=frames, seed=seed, rig=None, postures=None,
                                         fps=30.0, palm=None, background="plain", noise=0.0, blur=0.0, force=True))
    return folder


def bench(folder, detector, batch, render_frames, refine=0, right_check=True, stereo="tips"):
    from grefit.pipeline import LabelsDetector, Pipeline, load_detector
    from grefit.rig import default_palm_pose
    from grefit.rig import StereoRig
    from grefit.stereo_video import open_stereo

    rig = StereoRig.load(folder / "rig.yaml")
    palm = default_palm_pose()
    left, right = folder / "left.mp4", folder / "right.mp4"
    # decode alone
    t0 = time.perf_counter()
    with open_stereo(left, right) as reader:
        n_dec = sum(len(idx) for idx, _, _ in reader.batches(batch))
    t_decode = time.perf_counter() - t0
    det = LabelsDetector(folder / "labels.json") if detector == "labels" else load_detector(detector)
    pipe = Pipeline(rig, palm, det, refine=refine, right_check=right_check, stereo_mode=stereo)
    # warm-up on the first batch (graph tracing, compiled search, first-call allocations), then forgotten
    with open_stereo(left, right) as reader:
        _, l, r = next(iter(reader.batches(batch)))
        pipe.warm_up(l, r)
    t0 = time.perf_counter()
    with open_stereo(left, right) as reader:
        n = 0
        for idx, l, r in reader.batches(batch):
            pipe.process(idx, l, r)
            n += len(idx)
        dec_busy = reader.decode_seconds
    t_process = time.perf_counter() - t0
    # render stage
    from grefit.render import Renderer

    ren = Renderer(*rig.image_size)
    a = np.zeros(20)
    ren.render(a, rig, "left", palm)
    angles = np.zeros((render_frames, 20))
    t0 = time.perf_counter()
    for x in angles:
        ren.render(x, rig, "left", palm)
    # no frame rendered, no figure (the empty loop's time read as a render cost)
    t_render = (time.perf_counter() - t0) / render_frames if render_frames else None
    T = pipe.times
    return {
        "frames": n,
        "batch": batch,
        "detector": detector,
        "refine": refine,
        "right_check": right_check,
        "stereo": stereo,
        "cpu_count": os.cpu_count(),
        "decode_only_fps": n_dec / t_decode,
        "process_fps": n / t_process,
        "process_over_decode": t_process / t_decode,
        "ms_per_frame": {
            "decode": 1000 * dec_busy / n,
            "detect": 1000 * T.detect / n,
            "stereo": 1000 * T.stereo / n,
            "psom": 1000 * T.psom / n,
            "refine": 1000 * T.refine / n,
            "render": None if t_render is None else 1000 * t_render,
            "process_wall": 1000 * t_process / n,
        },
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description="throughput of grefit process, per stage")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--detector", choices=("cnn", "llm", "labels"), default="cnn")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--render-frames", type=int, default=30)
    ap.add_argument("--refine", type=int, default=0, help="analysis-by-synthesis rounds (default 0)")
    ap.add_argument("--no-right-check", action="store_true", help="--stereo template without the right-view check")
    ap.add_argument("--stereo", choices=("tips", "fused", "template"), default="tips", help="disparity source (default tips)")
    ap.add_argument("--clip", default=None,
                    help="folder of the clip (default out/bench_clip, the tool's cache; a folder of yours is used "
                         "if it holds --frames frames of --seed, and written over only with --fresh)")
    ap.add_argument("--fresh", action="store_true", help="synthesise the clip anew (over the --clip folder's clip)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    from tools._figures import check_out_dir, require_range

    require_range(ap, args, frames=(1, None), batch=(1, None), render_frames=(0, None), refine=(0, None),
                  seed=(0, None))
    check_out_dir(ap, args.clip, "--clip")
    if args.no_right_check and args.stereo != "template":  # as grefit process: the check is template stereo's
        ap.error(f"--no-right-check turns off --stereo template's right-view check; it does not apply with "
                 f"--stereo {args.stereo}")
    cache = ROOT / "out" / "bench_clip"
    clip = Path(args.clip) if args.clip else cache
    folder = make_clip(clip, args.frames, args.seed, args.fresh, own=clip.resolve() == cache.resolve())
    r = bench(Path(folder), args.detector, args.batch, args.render_frames, args.refine, not args.no_right_check,
              args.stereo)
    if args.json:
        print(json.dumps(r, indent=2))
        return 0
    ms = r["ms_per_frame"]
    print(f"{r['frames']} stereo pairs 640x480, batch {r['batch']}, detector {r['detector']}, refine {r['refine']}, "
          f"stereo {r['stereo']}{', right-view check ' + ('on' if r['right_check'] else 'off') if r['stereo'] == 'template' else ''}, "
          f"{r['cpu_count']} CPUs")
    print(f"{'stage':<14}{'ms/frame':>10}")
    for k in ("decode", "detect", "stereo", "psom", "refine", "render"):
        print(f"{k:<14}{'—' if ms[k] is None else format(ms[k], '.2f'):>10}")
    print(f"{'process wall':<14}{ms['process_wall']:>10.2f}   ({r['process_fps']:.1f} pairs/s; decode alone "
          f"{r['decode_only_fps']:.1f} pairs/s; process/decode = {r['process_over_decode']:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
