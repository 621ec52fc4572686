"""docs/pipeline_errors.png: where the pipeline's fingertip errors lie, as ``grefit evaluate`` measures them.

Left: the share of the measured visible fingertips above an error (the
forward kinematics of the recovered angles against the true tip), for the
default setting, ``--stereo fused``, ``--refine 1`` and true tip pixels
(``--detector oracle``), beside the PSOM stage alone (true 3-D tips fed to
the PSOMs), with the targets (mean 1 mm, max 4 mm) marked.  Right: the
default setting's fingertip error against the left view's detection error
of the same tip.

    .venv/bin/python tools/pipeline_error_figure.py [--n 1000] [--seed 0] [--out docs/pipeline_errors.png] [--force]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

#: (label, evaluate_postures keyword arguments): the README's accuracy table columns drawn here
SETTINGS = (
    ("CNN, --stereo tips (default)", {"detector": "cnn"}),
    ("CNN, --stereo fused", {"detector": "cnn", "pipeline_options": {"stereo_mode": "fused"}}),
    ("CNN, --refine 1", {"detector": "cnn", "pipeline_options": {"refine": 1}}),
    ("true tip pixels (oracle)", {"detector": "oracle"}),
)
COLOURS = ("magenta", "tab:orange", "tab:green", "tab:blue")


def measured_errors(per_tip):
    """Fingertip errors (mm) of the visible tips the pipeline measured, and their left-view detection errors (px)."""
    used = per_tip["visible"] & per_tip["found"]
    return per_tip["tip_err_mm"][used], per_tip["det_err_px"][used]


def _survival(ax, errors, **style):
    """The share of ``errors`` above each value, log-log (the tail that sets the maximum stays visible)."""
    e = np.sort(np.asarray(errors, dtype=float))
    share = 1.0 - np.arange(len(e)) / len(e)  # at e[i]: the share >= e[i]
    ax.loglog(np.maximum(e, 1e-3), share, drawstyle="steps-post", **style)


def main(argv=None):
    from tools._figures import parse_args, pyplot, save

    args = parse_args(argv, "pipeline error figure for the README", 1000,
                      "random postures (default 1000, as the README's table)", 0, ROOT / "docs" / "pipeline_errors.png")
    plt = pyplot()

    from grefit.evaluation import evaluate_postures, random_test_postures
    from grefit.rig import default_palm_pose, default_rig

    angles = random_test_postures(args.n, args.seed)
    rig, palm = default_rig(), default_palm_pose()
    runs = []
    for label, kw in SETTINGS:
        s = evaluate_postures(angles, rig, palm, progress=True, per_tip=True, **kw)
        runs.append((label, s))
        print(f"{label}: fingertip mean {s['fingertip_mean_mm']:.3f} mm, max {s['fingertip_max_mm']:.2f} mm, "
              f"{s['n_measured']} of {s['n_visible_tips']} visible tips measured")

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(13, 5.2), gridspec_kw={"width_ratios": [1.3, 1]})
    for (label, s), colour in zip(runs, COLOURS):
        e = measured_errors(s["per_tip"])[0]
        _survival(ax, e, color=colour, label=f"{label}: mean {e.mean():.2f}, max {e.max():.1f} mm ({len(e)} tips)")
    p = runs[0][1]["per_tip"]["psom_err_mm"].ravel()
    _survival(ax, p, color="grey", ls="--", label=f"PSOM stage alone: mean {p.mean():.3f}, max {p.max():.2f} mm")
    for x, y, text in ((1.0, 0.01, "mean target 1 mm"), (4.0, 0.3, "max target 4 mm")):
        ax.axvline(x, color="black", lw=0.8, ls=":")
        ax.text(x * 1.08, y, text, fontsize=8, rotation=90, va="center")
    ax.set_xlim(5e-3, 100)
    ax.set_xlabel("fingertip error (mm, log scale)")
    ax.set_ylabel("share of the measured visible tips with a larger error")
    ax.set_title(f"grefit evaluate --n {args.n} --seed {args.seed}: 640×480 stereo renders, default rig", fontsize=10)
    ax.legend(loc="lower left", fontsize=8)
    ax.grid(True, which="both", alpha=0.3)

    tip, det = measured_errors(runs[0][1]["per_tip"])
    ax2.loglog(np.maximum(det, 1e-2), np.maximum(tip, 1e-3), ".", ms=3, alpha=0.4, color="magenta")
    ax2.axhline(4.0, color="black", lw=0.8, ls=":")
    ax2.set_xlabel("left-view detection error of the tip (px, log scale)")
    ax2.set_ylabel("fingertip error (mm, log scale)")
    ax2.set_title("default setting: each measured visible tip", fontsize=10)
    ax2.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    save(fig, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
