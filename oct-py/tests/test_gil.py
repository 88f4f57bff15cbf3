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


def test_pushes_from_two_threads_overlap(frames):
    # Each thread times its own pushes. With the GIL held through a push, the other thread
    # could not even enter its call, so no two pushes would ever overlap in time; with it
    # released they do (on one core too: the kernel interleaves them). This replaced a
    # speed ratio (parallel / series < 0.95) that measured 0.70 - 0.87 when written and
    # 0.90 - 0.99 on 2026-12-24 with the code before and after that day's changes alike:
    # with RAYON_NUM_THREADS=1 both stabilisers' parallel sections queue on one worker, so
    # the ratio measured the stabiliser's share of Rayon work, not the GIL.
    stabs = [eo.Stabilizer(), eo.Stabilizer()]
    for s in stabs:
        s.push(frames[0])
    spans = [[], []]
    go = threading.Barrier(2)

    def work(k):
        go.wait()
        for f in frames[1:]:
            t0 = time.perf_counter()
            stabs[k].push(f)
            spans[k].append((t0, time.perf_counter()))

    ts = [threading.Thread(target=work, args=(k,)) for k in range(2)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    overlap = sum(max(0.0, min(a1, b1) - max(a0, b0)) for a0, a1 in spans[0] for b0, b1 in spans[1])
    busy = sum(b - a for a, b in spans[0])
    # Held, the overlap would be zero; measured here it is most of a thread's busy time.
    assert overlap > 0.25 * busy, (overlap, busy)
