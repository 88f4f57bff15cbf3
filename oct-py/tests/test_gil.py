"""The GIL is released while Rust works."""

import os
import threading
import time

import numpy as np
import pytest

import endoscopic_oct as eo


@pytest.fixture(scope="module")
def frames():
    v = eo.nurd_video(frames=9, n_alines=832, depth=512, mode="noise", seed=1)
    return v["raw"]


def push_all(stab, frames):
    for f in frames:
        stab.push(f)


def test_python_runs_while_push_works(frames):
    stab = eo.Stabilizer()
    stab.push(frames[0])
    ticks = 0
    done = threading.Event()

    def work():
        push_all(stab, frames[1:])
        done.set()

    t = threading.Thread(target=work)
    t.start()
    while not done.is_set():
        ticks += 1
        time.sleep(0)
    t.join()
    # With the GIL held through each push, this loop could only run between pushes.
    assert ticks > 100, ticks


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="needs two cores")
def test_two_threads_push_faster_than_in_series(frames):
    def run(parallel):
        stabs = [eo.Stabilizer(), eo.Stabilizer()]
        for s in stabs:
            s.push(frames[0])
        start = time.perf_counter()
        if parallel:
            ts = [threading.Thread(target=push_all, args=(s, frames[1:])) for s in stabs]
            for t in ts:
                t.start()
            for t in ts:
                t.join()
        else:
            for s in stabs:
                push_all(s, frames[1:])
        return time.perf_counter() - start

    # Alternate the two, best of five each, so a passing load on the machine hits both alike.
    # With the GIL held through a push the two threads would take turns: parallel >= series,
    # in every attempt. Released, they overlap, but not fully: conftest's RAYON_NUM_THREADS=1
    # gives Rayon's global pool one worker, and both stabilisers' parallel sections queue on
    # it. Measured ratios on 2-vCPU machines: 0.70 to 0.87 (a 0.85 bound failed CI at 0.872
    # and 0.87), and once 0.955 during a clean-clone CI run (0.83 - 0.87 in four reruns
    # right after). So up to three attempts: one that overlaps passes, a held GIL fails all.
    ratios = []
    for _ in range(3):
        series, parallel = float("inf"), float("inf")
        for _ in range(5):
            series = min(series, run(False))
            parallel = min(parallel, run(True))
        ratios.append(parallel / series)
        if parallel < 0.95 * series:
            return
    pytest.fail(f"parallel / series in three attempts: {', '.join(f'{r:.3f}' for r in ratios)} (need < 0.95)")
