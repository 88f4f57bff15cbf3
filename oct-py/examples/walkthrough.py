"""Simulate, stabilise, segment and plot: the walkthrough of docs/python.md.

    pip install ./oct-py matplotlib
    python oct-py/examples/walkthrough.py [--out walkthrough.png]
"""

import argparse
import time

import numpy as np

import endoscopic_oct as eo


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="walkthrough.png", help="figure to write (PNG)")
    ap.add_argument("--frames", type=int, default=24)
    args = ap.parse_args()

    # 1. A catheter pullback with strong NURD, and its truth.
    sim = eo.simulate_catheter(frames=args.frames, n_alines=512, depth=384, style="clinical", nurd="strong", seed=4)
    raw = sim["image"]  # float32 (frames, n_alines, depth) in [0, 1]
    print(f"simulated {raw.shape}, true rotation {sim['rotation'][-1]:+.1f} A-lines at the last frame")

    # 2. Stabilise frame by frame (as an acquisition loop would), with the GIL released.
    stab = eo.Stabilizer()  # graph search + sheath FFT rotation; estimator="cnn" for the learned branches
    corrected, warps, quality = [], [], []
    t0 = time.perf_counter()
    for frame in raw:
        out = stab.push(frame)
        corrected.append(out.frame)
        warps.append(out.warp)
        quality.append(np.nan if out.quality is None else out.quality)
    ms = (time.perf_counter() - t0) * 1e3 / len(raw)
    corrected, warps = np.stack(corrected), np.stack(warps)
    truth = sim["warp_relative"]
    err = np.mean((warps[1:] - truth[1:]) ** 2)
    print(f"stabilised at {ms:.1f} ms/frame; warp error {err:.2f} px^2 (uncorrected {np.mean(truth[1:] ** 2):.2f})")

    # 3. Segment the corrected frames: surfaces [n, n_obj, 3, n_alines] and a quality score.
    surfaces, names, score = eo.segment(corrected, model="classical", quality=True)
    tissue = surfaces[:, names.index("tissue")]
    print(f"segmented {names}; quality {np.nanmin(score):.2f} .. {np.nanmax(score):.2f}")

    # 4. Plot.
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = len(raw) - 1
    fig, ax = plt.subplots(1, 4, figsize=(16, 4.2))
    ax[0].imshow(raw[:, :, 40:120].mean(axis=2).T, aspect="auto", cmap="gray")
    ax[0].set(title="en face, raw (depth 40-120)", xlabel="frame", ylabel="A-line")
    ax[1].imshow(corrected[:, :, 40:120].mean(axis=2).T, aspect="auto", cmap="gray")
    ax[1].set(title="en face, stabilised", xlabel="frame")
    ax[2].plot(truth[k], label="true warp")
    ax[2].plot(warps[k], "--", label="estimated")
    ax[2].set(title=f"warp of frame {k}", xlabel="A-line", ylabel="A-lines")
    ax[2].legend()
    ax[3].imshow(eo.scan_convert(corrected[k], size=512, probe_offset=20), cmap="gray")
    n, depth = corrected[k].shape
    present = tissue[k, 2] >= 0.5
    theta = 2 * np.pi * np.arange(n) / n
    scale = 512 / 2 / (depth + 20)  # output pixels per depth sample (oct_core::ScanGeometry)
    rho = (tissue[k, 0] + 20) * scale
    c = (512 - 1) / 2
    ax[3].plot(np.where(present, c + rho * np.cos(theta), np.nan), np.where(present, c + rho * np.sin(theta), np.nan),
               "r-", lw=1, label="tissue surface")
    ax[3].set(title=f"frame {k}, scan-converted (quality {score[k]:.2f})")
    ax[3].axis("off")
    ax[3].legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(args.out, dpi=80)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
