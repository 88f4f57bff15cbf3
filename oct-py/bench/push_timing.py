"""Per-frame cost of Stabilizer.push from Python, to compare with the Rust call.

    pip install ./oct-py          # the release wheel
    python oct-py/bench/push_timing.py
    cargo bench --bench stabilizer -- 'push_832x512$'    # the Rust call (criterion)

Both push 832 x 512 frames of a NURD video (noise mode) cycling through frames 1..15 after
frame 0, with the default stabiliser (graph search + sheath FFT, w = 64, h = 3). Prints the
median and the 10th / 90th percentiles over the pushes (ms).
"""

import argparse
import time

import numpy as np

import endoscopic_oct as eo


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pushes", type=int, default=300)
    ap.add_argument("--estimator", default="gs")
    args = ap.parse_args()
    frames = eo.nurd_video(frames=16, n_alines=832, depth=512, mode="noise", seed=1)["raw"]
    stab = eo.Stabilizer(estimator=args.estimator)
    stab.push(frames[0])
    for k in range(1, 16):  # warm-up
        stab.push(frames[k])
    times = []
    k = 1
    for _ in range(args.pushes):
        f = frames[k]
        t0 = time.perf_counter()
        stab.push(f)
        times.append((time.perf_counter() - t0) * 1e3)
        k = k % 15 + 1
    t = np.array(times)
    print(
        f"Stabilizer.push 832x512 ({args.estimator}) from Python: median {np.median(t):.3f} ms, "
        f"p10 {np.percentile(t, 10):.3f}, p90 {np.percentile(t, 90):.3f} over {len(t)} pushes"
    )


if __name__ == "__main__":
    main()
