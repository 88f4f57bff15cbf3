"""The Python package gives what the Rust API gives on the same input.

The expected arrays in tests/data were written by the Rust API, and the Rust test
`tests/suite/python_fixtures.rs` (cargo test) checks them against it on every run.
"""

import numpy as np

import endoscopic_oct as eo

VIDEO = dict(frames=4, n_alines=96, depth=64, mode="speckle", seed=7)


def close(a, b, tol=1e-4):
    assert a.shape == b.shape, (a.shape, b.shape)
    worst = float(np.max(np.abs(a.astype(np.float64) - b.astype(np.float64))))
    assert worst <= tol, f"differs by up to {worst}"


def test_nurd_generator_equals_rust(fixtures):
    v = eo.nurd_video(**VIDEO)
    assert v["raw"].dtype == np.float32
    close(v["raw"], fixtures["video"], tol=0.0)
    assert v["warp"].shape == (4, 96) and v["surfaces"].shape[0] == 4


def test_stabilizer_stream_equals_rust(fixtures):
    out = eo.Stabilizer().correct_stream(fixtures["video"])
    close(out["frames"], fixtures["stabilized"])
    close(out["warps"], fixtures["warps"])
    assert np.isnan(out["quality"][0]) and np.all(out["quality"][1:] > 0.5)


def test_push_equals_correct_stream(fixtures):
    stab = eo.Stabilizer()
    pushed = [stab.push(f) for f in fixtures["video"]]
    assert [c.index for c in pushed] == [0, 1, 2, 3]
    assert pushed[0].relative is None and pushed[0].quality is None
    assert pushed[1].relative.shape == (96,)
    close(np.stack([c.frame for c in pushed]), fixtures["stabilized"])
    close(np.stack([c.warp for c in pushed]), fixtures["warps"])
    assert stab.frames_seen == 4
    assert set(pushed[1].timings) == {"correlation", "warp_estimate", "rotation", "fusion_warp", "wall"}


def test_classical_segmentation_equals_rust(fixtures):
    surfaces, names = eo.segment(fixtures["video"], model="classical")
    assert names == ["sheath", "tissue"]
    close(surfaces, fixtures["classical_surfaces"])
    # The classical encoder is the default (the best on held-out styles, docs/acenet.md).
    default, names = eo.segment(fixtures["video"])
    assert names == eo.Segmenter().objects == ["sheath", "tissue"]
    close(default, fixtures["classical_surfaces"])


def test_acenet_segmentation_equals_rust(fixtures):
    seg = eo.Segmenter("oct")
    surfaces, names, quality = seg.segment(fixtures["video"], quality=True)
    assert names == seg.objects == ["sheath", "mucosa", "submucosa", "muscularis"]
    close(surfaces, fixtures["oct_surfaces"])
    assert quality.shape == (4,) and np.all((quality >= 0) & (quality <= 1))


def test_arm_forward_equals_rust(fixtures):
    pose = eo.ContinuumModel("arm").forward([0.3, 0.2, 0.01])
    close(pose, fixtures["arm_pose"], tol=1e-6)
