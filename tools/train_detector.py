#!/usr/bin/env python
"""Train the fingertip detectors (CNN and LLM baseline) on rendered data; write data/detector_*.

    .venv/bin/python tools/train_detector.py                # full training (CPU, 2 threads)
    .venv/bin/python tools/train_detector.py --only llm     # retrain one detector on the cached renders

The renders are made once and cached under /tmp (GREFIT_DETECT_CACHE); the
same ``--n``/``--seed`` reuse them.  Everything draws from ``--seed``, so a
rerun with the same arguments and thread count gives the same weights.
Writes ``detector_cnn.pt`` (a torch state_dict of both stages),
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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--n", type=int, default=10000, help="rendered training images (default 10000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--coarse-epochs", type=int, default=12)
    ap.add_argument("--fine-epochs", type=int, default=6)
    ap.add_argument("--only", choices=("all", "cnn", "llm"), default="all")
    ap.add_argument("--out", default=None, help="output folder (default: the repository's data/)")
    ap.add_argument("--cache", default=None, help="render cache folder (default /tmp/grefit_detect_cache)")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)

    import torch

    torch.set_num_threads(args.threads)
    from grefit.detect.common import DATA_DIR
    from grefit.detect.data import load_dataset, render_dataset

    out = args.out or DATA_DIR
    os.makedirs(out, exist_ok=True)
    t_start = time.time()

    def log(msg):
        print(f"[{time.time() - t_start:7.1f} s] {msg}", flush=True)

    report_path = os.path.join(out, "detector_train.json")
    report = {}
    if os.path.exists(report_path):
        with open(report_path) as f:
            report = json.load(f)
    report.update({"n": args.n, "seed": args.seed, "threads": args.threads})

    t0 = time.time()
    folder = render_dataset(args.n, args.seed, root=args.cache, log=log)
    ds = load_dataset(folder)
    report["render_s"] = round(time.time() - t0, 1)
    log(f"dataset ready in {folder} ({report['render_s']} s)")
    n = args.n
    n_val = max(2, n // 20)
    idx = np.random.default_rng(args.seed).permutation(n)
    train_idx, val_idx = np.sort(idx[n_val:]), np.sort(idx[:n_val])

    if args.only in ("all", "cnn"):
        from grefit.detect.train import coarse_errors, fine_errors, train_coarse, train_fine

        t0 = time.time()
        coarse, hist_c = train_coarse(ds, train_idx, epochs=args.coarse_epochs, seed=args.seed, log=log)
        err, vis = coarse_errors(coarse, ds, val_idx)
        e_vis = err[vis]
        d = np.linalg.norm(e_vis, axis=1)
        report["coarse"] = {"seconds": round(time.time() - t0, 1), "loss": hist_c,
                            "val_mean_px": float(d.mean()), "val_p95_px": float(np.percentile(d, 95))}
        log(f"coarse: val mean {d.mean():.2f} px, p95 {np.percentile(d, 95):.2f} px")
        t0 = time.time()
        fine, hist_f = train_fine(ds, train_idx, err_pool=e_vis, epochs=args.fine_epochs, seed=args.seed, log=log)
        fe = fine_errors(fine, ds, val_idx, e_vis, seed=args.seed)
        report["fine"] = {"seconds": round(time.time() - t0, 1), "loss": hist_f,
                          "val_mean_px": float(fe.mean()), "val_p95_px": float(np.percentile(fe, 95))}
        log(f"fine: val mean {fe.mean():.3f} px, p95 {np.percentile(fe, 95):.3f} px")
        state = {f"coarse.{k}": v for k, v in coarse.state_dict().items()}
        state.update({f"fine.{k}": v for k, v in fine.state_dict().items()})
        path = os.path.join(out, "detector_cnn.pt")
        torch.save(state, path)
        log(f"wrote {path} ({os.path.getsize(path) / 1e6:.2f} MB)")

    if args.only in ("all", "llm"):
        from grefit.detect.hierarchy import train_llm_detector

        det, rep = train_llm_detector(ds, train_idx, val_idx, seed=args.seed, log=log)
        path = os.path.join(out, "detector_llm.npz")
        det.save(path)
        report["llm"] = rep
        log(f"wrote {path} ({os.path.getsize(path) / 1e6:.2f} MB)")

    report["total_s_last_run"] = round(time.time() - t_start, 1)
    with open(report_path, "w") as f:
        json.dump(report, f, indent=1)
    log(f"done; report in {report_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
