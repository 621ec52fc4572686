#!/usr/bin/env python
"""Train the fingertip detectors (CNN and LLM baseline) on rendered data; write data/detector_*.

    .venv/bin/python tools/train_detector.py --force              # full training (CPU, 2 threads) into data/
    .venv/bin/python tools/train_detector.py --only llm --force   # retrain one detector on the cached renders
    .venv/bin/python tools/train_detector.py --out DIR            # train elsewhere; data/ is left alone

Existing weights in ``--out`` (by default the committed ones in data/) are
kept unless --force.

The renders are made once and cached under /tmp (GREFIT_DETECT_CACHE); the
same ``--n``/``--seed`` reuse them.  Everything draws from ``--seed``, so a
rerun with the same arguments and thread count gives the same weights.
Writes ``detector_cnn.pt`` (a torch state_dict of the three stages),
``detector_llm.npz`` and ``detector_train.json`` (timings, losses and
validation errors) into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

os.environ.setdefault("__EGL_VENDOR_LIBRARY_FILENAMES", "/usr/share/glvnd/egl_vendor.d/50_mesa.json")

from grefit.rig import atomic_write  # noqa: E402  (every file it writes: a temporary, renamed into place)


def _summary(err):
    d = np.linalg.norm(err, axis=-1)
    return {"val_mean_px": round(float(d.mean()), 3), "val_p95_px": round(float(np.percentile(d, 95)), 3)}


def stage_plan(args, out):
    """(stages to train, the stage weights already in ``out``, stages to start afresh); ValueError if they do not fit.

    Checked by ``main`` before anything is rendered: an unknown stage was refused only after the data set.
    """
    import torch

    from grefit.detect.cnn import split_state

    path = os.path.join(out, "detector_cnn.pt")
    stages = [s for s in args.stages.split(",") if s]
    fresh = {s for s in args.fresh.split(",") if s}
    for flag, names in (("--stages", stages), ("--fresh", fresh)):
        unknown = sorted(set(names) - {"coarse", "mid", "fine"})
        if unknown:
            raise ValueError(f"unknown {flag} {unknown} (coarse, mid, fine)")
    try:
        have = split_state(torch.load(path, map_location="cpu", weights_only=True)) if os.path.exists(path) else {}
    except Exception as e:  # noqa: BLE001 - torch's unpickler raises many kinds: say which file
        if args.resume:
            raise ValueError(f"--resume: {path} holds no CNN weights ({type(e).__name__})") from None
        have = {}  # replaced (with --force) by the stages trained now; the check below names what they lack
    missing = sorted({"coarse", "fine"} - set(stages) - set(have))
    if missing:
        raise ValueError(f"{path} has no {missing} stage weights: train them (--stages)")
    if args.resume and not set(stages) - fresh <= set(have):
        raise ValueError(f"--resume: {path} lacks some of the stages {stages}")
    return stages, have, fresh


def train_cnn(args, ds, train_idx, val_idx, out, report, log, plan):
    """Stages coarse -> mid -> fine; each crop stage learns behind the previous stage's validation errors.

    ``plan``: :func:`stage_plan`'s answer, made before the data set was rendered.
    """
    import torch

    from grefit.detect.train import COARSE_LR, CROP_LR, coarse_errors, fine_errors, train_coarse, train_fine

    path = os.path.join(out, "detector_cnn.pt")
    stages, have, fresh = plan
    nets = {}
    epochs = {"coarse": args.coarse_epochs, "mid": args.mid_epochs, "fine": args.fine_epochs}
    pool = None
    for stage in ("coarse", "mid", "fine"):
        t0 = time.time()
        if stage not in stages and stage not in have:
            continue  # an optional stage (mid) that this model does without
        if stage in stages:
            init = have[stage] if args.resume and stage not in fresh else None
            if stage == "coarse":
                net, hist = train_coarse(ds, train_idx, epochs=epochs[stage], seed=args.seed, log=log, net=init,
                                         lr=COARSE_LR * args.lr_scale)
            else:
                net, hist = train_fine(ds, train_idx, err_pool=pool, epochs=epochs[stage], seed=args.seed, log=log,
                                       level=stage, net=init, lr=CROP_LR * args.lr_scale)
            run = {"seconds": round(time.time() - t0, 1), "epochs": epochs[stage], "loss": hist}
            if init is not None:  # a further training cycle from the weights there were
                report[stage] = {"runs": report.get(stage, {}).get("runs", [report.get(stage, {})]) + [run]}
            else:
                report[stage] = run
        else:
            net = have[stage].eval()
            log(f"{stage}: kept from {path}")
        nets[stage] = net
        if stage == "coarse":
            err, vis = coarse_errors(net, ds, val_idx)
            err = err[vis]
        else:
            err = fine_errors(net, ds, val_idx, pool, seed=args.seed, level=stage)
        report.setdefault(stage, {}).update(_summary(err))
        log(f"{stage}: val mean {report[stage]['val_mean_px']:.3f} px, p95 {report[stage]['val_p95_px']:.3f} px")
        pool = err
    state = {f"{stage}.{k}": v for stage, net in nets.items() for k, v in net.state_dict().items()}
    def save(tmp):
        with open(tmp, "wb") as f:  # torch.save(state, tmp) named the archive after the random temporary
            torch.save(state, f)

    atomic_write(path, save)
    log(f"wrote {path} ({os.path.getsize(path) / 1e6:.2f} MB)")


def _check_overwrite(ap, args, out):
    """Refuse to replace existing weights (the committed ones, by default) unless asked to."""
    targets = []
    if args.only in ("all", "cnn"):
        targets.append(os.path.join(out, "detector_cnn.pt"))
    if args.only in ("all", "llm"):
        targets.append(os.path.join(out, "detector_llm.npz"))
    for path in targets:
        if os.path.exists(path) and not args.force:
            if args.resume and path.endswith(".pt"):  # it trains these weights further and replaces them
                ap.error(f"--resume trains {path} further in place: add --force to replace it "
                         "(or copy it into --out DIR and resume there)")
            ap.error(f"{path} exists: use --force to replace it (or --out DIR to train elsewhere)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10000, help="rendered training images (default 10000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--coarse-epochs", type=int, default=40)
    ap.add_argument("--mid-epochs", type=int, default=16)
    ap.add_argument("--fine-epochs", type=int, default=12)
    ap.add_argument("--stages", default="coarse,mid,fine",
                    help="CNN stages to train (default all); the others are kept from the --out weights")
    ap.add_argument("--resume", action="store_true",
                    help="start the --stages from the weights in --out (one more training cycle) instead of afresh")
    ap.add_argument("--fresh", default="",
                    help="with --resume: these stages start afresh all the same (e.g. after a change of design)")
    ap.add_argument("--only", choices=("all", "cnn", "llm"), default="all")
    ap.add_argument("--out", default=None, help="output folder (default: the repository's data/)")
    ap.add_argument("--cache", default=None, help="render cache folder (default /tmp/grefit_detect_cache)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--rig", default=None, metavar="RIG.yaml",
                    help="render the scenes through this rig's cameras (default data/rig.yaml): "
                         "train for the rig the detector will see")
    ap.add_argument("--right-fraction", type=float, default=0.5,
                    help="fraction of the scenes rendered through the rig's right camera (default 0.5; "
                         "the cycles before the fifth used 0)")
    ap.add_argument("--force", action="store_true",
                    help="replace existing weights in --out (by default the committed ones in data/)")
    ap.add_argument("--lr-scale", type=float, default=1.0,
                    help="multiply every stage's peak learning rate (default 1; below 1 for a gentler "
                         "--resume cycle)")
    args = ap.parse_args(argv)
    from tools._figures import check_out_dir, require_range

    # each of these ended in a traceback, some after the whole data set was rendered
    require_range(ap, args, n=(3, None), seed=(0, None), threads=(1, None))  # n: 2 validation images and one more
    if not args.lr_scale > 0:
        ap.error(f"--lr-scale must be > 0, got {args.lr_scale}")
    if not 0.0 <= args.right_fraction <= 1.0:  # before --out is made
        ap.error(f"--right-fraction must lie in [0, 1], got {args.right_fraction}")
    check_out_dir(ap, args.out)

    import torch

    torch.set_num_threads(args.threads)
    from grefit.detect.common import DATA_DIR
    from grefit.detect.data import load_dataset, render_dataset

    out = args.out or DATA_DIR
    _check_overwrite(ap, args, out)
    plan = None
    if args.only in ("all", "cnn"):
        try:
            plan = stage_plan(args, out)
        except ValueError as e:
            ap.error(str(e))
    os.makedirs(out, exist_ok=True)
    t_start = time.time()

    def log(msg):
        print(f"[{time.time() - t_start:7.1f} s] {msg}", flush=True)

    report_path = os.path.join(out, "detector_train.json")
    report = {}
    if os.path.exists(report_path):
        with open(report_path) as f:
            report = json.load(f)
    report.update({"n": args.n, "seed": args.seed, "threads": args.threads, "right_fraction": args.right_fraction})
    from grefit.detect.data import SceneSampler

    t0 = time.time()
    rig = None
    if args.rig:
        from grefit.detect.common import TRAINED_SIZE
        from grefit.rig import StereoRig

        try:
            rig = StereoRig.load(args.rig)
        except (OSError, ValueError) as e:
            ap.error(f"--rig: {e}")
        if tuple(rig.image_size) != TRAINED_SIZE:
            ap.error(f"--rig: the detector works at {TRAINED_SIZE[0]}x{TRAINED_SIZE[1]}, this rig's images are "
                     f"{rig.image_size[0]}x{rig.image_size[1]}")
    report["rig"] = os.path.abspath(args.rig) if args.rig else "data/rig.yaml (default)"
    folder = render_dataset(args.n, args.seed, root=args.cache, log=log, sampler=SceneSampler(p_right=args.right_fraction),
                            rig=rig)
    ds = load_dataset(folder)
    report["render_s"] = round(float(ds["meta"]["seconds"]), 1)  # what rendering took, cached or not
    log(f"dataset ready in {folder} ({time.time() - t0:.1f} s; rendered in {report['render_s']} s)")
    n = args.n
    n_val = max(2, n // 20)
    idx = np.random.default_rng(args.seed).permutation(n)
    train_idx, val_idx = np.sort(idx[n_val:]), np.sort(idx[:n_val])

    if args.only in ("all", "cnn"):
        train_cnn(args, ds, train_idx, val_idx, out, report, log, plan)

    if args.only in ("all", "llm"):
        from grefit.detect.hierarchy import train_llm_detector

        det, rep = train_llm_detector(ds, train_idx, val_idx, seed=args.seed, log=log)
        path = os.path.join(out, "detector_llm.npz")
        atomic_write(path, det.save)
        report["llm"] = rep
        log(f"wrote {path} ({os.path.getsize(path) / 1e6:.2f} MB)")

    report["total_s_last_run"] = round(time.time() - t_start, 1)
    def write_report(tmp):
        with open(tmp, "w") as f:
            json.dump(report, f, indent=1)

    atomic_write(report_path, write_report)
    log(f"done; report in {report_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
