"""Round trips through NumPy, the accepted dtypes and layouts, and the other bindings."""

import numpy as np
import pytest

import endoscopic_oct as eo


def test_npy_round_trip_keeps_values(tmp_path):
    rng = np.random.default_rng(1)
    for dtype, hi in [(np.uint8, 255), (np.uint16, 65535)]:
        a = rng.integers(0, hi, size=(3, 16, 12), dtype=dtype)
        p = tmp_path / f"{np.dtype(dtype).name}.npy"
        eo.write_npy(p, a)
        back = eo.read_stream(p)
        assert back.dtype == np.float32 and back.shape == a.shape
        assert np.array_equal(back, a.astype(np.float32))
        assert np.array_equal(np.load(p), a)
    f = rng.random((2, 16, 12), dtype=np.float32)
    eo.write_npy(tmp_path / "f.npy", f)
    assert np.array_equal(eo.read_stream(tmp_path / "f.npy"), f)


def test_write_refuses_to_overwrite(tmp_path):
    p = tmp_path / "a.npy"
    eo.write_npy(p, np.zeros((2, 2), np.float32))
    with pytest.raises(FileExistsError, match="a.npy"):
        eo.write_npy(p, np.ones((2, 2), np.float32))
    assert np.all(np.load(p) == 0)
    eo.write_npy(p, np.ones((2, 2), np.float32), overwrite=True)
    assert np.all(np.load(p) == 1)


def test_integer_frames_equal_their_float_values(fixtures):
    v = fixtures["video"]
    as_u16 = np.round(v * 1000).astype(np.uint16)
    a = eo.Stabilizer().correct_stream(as_u16)
    b = eo.Stabilizer().correct_stream(as_u16.astype(np.float32))
    assert np.array_equal(a["frames"], b["frames"]) and np.array_equal(a["warps"], b["warps"])
    # Segmentation scales integers to [0, 1].
    as_u8 = np.round(np.clip(v, 0, 1) * 255).astype(np.uint8)
    s8, _ = eo.segment(as_u8, model="classical")
    sf, _ = eo.segment(as_u8.astype(np.float32) * np.float32(1 / 255), model="classical")
    assert np.array_equal(s8, sf)


def test_float64_is_converted_with_a_warning(fixtures):
    v = fixtures["video"]
    with pytest.warns(UserWarning, match="float64"):
        a = eo.Stabilizer().correct_stream(v.astype(np.float64))
    b = eo.Stabilizer().correct_stream(v)
    assert np.array_equal(a["frames"], b["frames"])


def test_non_contiguous_views_are_read_correctly(fixtures):
    v = fixtures["video"]
    flipped = np.ascontiguousarray(v[:, :, ::-1])
    a, _ = eo.segment(flipped[:, :, ::-1], model="classical")  # a strided view
    b, _ = eo.segment(v, model="classical")
    assert np.array_equal(a, b)


def test_scan_convert_shapes_and_disc():
    frame = np.ones((64, 40), np.float32)
    img = eo.scan_convert(frame, size=101)
    assert img.shape == (101, 101) and img.dtype == np.float32
    assert img[50, 50] == pytest.approx(1.0) and img[0, 0] == 0.0
    stack = eo.scan_convert(np.stack([frame, 2 * frame]), size=64)
    assert stack.shape == (2, 64, 64) and stack[1].max() == pytest.approx(2.0)


def test_simulator_returns_consistent_truth():
    sim = eo.simulate_catheter(frames=3, n_alines=128, depth=96, style="clinical", nurd="strong", seed=3)
    assert sim["image"].shape == (3, 128, 96) and sim["image"].dtype == np.float32
    assert 0.0 <= sim["image"].min() and sim["image"].max() <= 1.0
    assert sim["surfaces"].shape == (3, 5, 3, 128) and sim["objects"][:2] == ["sheath", "tissue"]
    assert np.all(sim["warp_relative"][0] == 0)
    np.testing.assert_allclose(sim["rotation"], sim["warp_absolute"].mean(axis=1), atol=1e-4)
    assert sim["contact"].dtype == np.bool_ and np.all(np.diff(sim["time_s"]) > 0)
    again = eo.simulate_catheter(frames=3, n_alines=128, depth=96, style="clinical", nurd="strong", seed=3)
    assert np.array_equal(sim["image"], again["image"])


def test_dicom_reader_matches_pydicom(repo):
    d = repo / "oct-core/tests/data/dicom"
    stream, meta = eo.read_dicom(d / "ivoct_processing.dcm")
    assert meta["kind"] == "ivoct-for-processing" and meta["padded_alines"] == 8
    assert stream.ndim == 3 and stream.dtype == np.float32
    # The pixels pydicom gives (written by make_fixtures.py), after the padding, seam and
    # Z-offset steps: the same values, not only the same shape.
    want = np.load(d / "ivoct_processing_expected.npy")
    assert stream.shape == want.shape == (3, 64, 48)
    np.testing.assert_array_equal(stream, want)
    assert np.array_equal(eo.read_stream(d / "ivoct_processing.dcm"), stream)
    pres, meta = eo.read_dicom(d / "ivoct_presentation.dcm")
    assert meta["centre"] is not None and pres.shape[1] == 512


def test_kinematics_and_controller_step():
    arm = eo.ContinuumModel("arm")
    q = np.array(arm.home())
    pose, jac = arm.tip_state(q)
    assert pose.shape == (4, 4) and jac.shape == (6, arm.dof)
    np.testing.assert_allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-12)
    # The linear Jacobian matches finite differences of the position.
    q1 = q + np.array([1e-6, 0.0, 0.0])
    fd = (arm.forward(q1)[:3, 3] - pose[:3, 3]) / 1e-6
    np.testing.assert_allclose(jac[:3, 0], fd, atol=1e-5)

    ctrl = eo.ContactController(drive="arm", pixel_size_m=20e-6)
    lo, hi, vmax = ctrl.limits
    n = 100
    sheath = np.stack([np.full(n, 70.0), np.full(n, 80.0), np.ones(n)])
    tissue_far = np.stack([np.full(n, 150.0), np.full(n, 150.0), np.ones(n)])
    surfaces = np.stack([sheath, tissue_far]).astype(np.float32)
    step = ctrl.step(surfaces, ["sheath", "tissue"], bending=0.2, axial_position=0.03, axial_sensitivity=0.01)
    assert step["tissue_found"] and step["contact_ratio"] == 0.0
    assert lo <= step["bending"] <= hi and abs(step["speed"]) <= vmax
    assert step["mode"] in {"track", "hold", "back-off", "force-limit"}
    # No tissue in view: the tissue is beyond the field of view. The filter takes the first
    # jump for an outlier and accepts it when it persists.
    unseen = surfaces.copy()
    unseen[1, 2] = 0.0
    first = ctrl.step(unseen, ["sheath", "tissue"], bending=0.2, axial_position=0.03, axial_sensitivity=0.01)
    step = ctrl.step(unseen, ["sheath", "tissue"], bending=0.2, axial_position=0.03, axial_sensitivity=0.01)
    assert first["distance_ratio"] < 1.0 and not step["tissue_found"] and step["distance_ratio"] == 1.0
    # Segmentation failed (None) after a reset: hold, then back off, inside the limits.
    ctrl.reset()
    modes = []
    for _ in range(200):
        step = ctrl.step(None, ["sheath", "tissue"], bending=0.2, axial_position=0.03, axial_sensitivity=0.01)
        assert lo <= step["bending"] <= hi and abs(step["speed"]) <= vmax
        modes.append(step["mode"])
    assert modes[0] == "hold" and modes[-1] == "back-off" and step["speed"] <= 0


def test_tiff_stacks_are_read(repo):
    d = repo / "oct-core/tests/data"
    ij = eo.read_stream(d / "imagej_f32.tif")
    assert np.array_equal(ij, np.arange(2 * 5 * 7, dtype=np.float32).reshape(2, 5, 7))
    z = eo.read_stream(d / "deflate_u8.tif")
    expect = (np.arange(5 * 16 * 9).reshape(5, 16, 9) % 251).astype(np.float32)
    assert np.array_equal(z, expect)


def test_frames_iterates_the_stream_read_stream_reads(tmp_path, repo):
    rng = np.random.default_rng(4)
    a = rng.integers(0, 255, size=(9, 16, 12), dtype=np.uint8)
    np.save(tmp_path / "c.npy", a)
    np.save(tmp_path / "f.npy", np.asfortranarray(a.astype(np.float32)))
    for name in ["c.npy", "f.npy"]:
        it = eo.frames(tmp_path / name)
        assert len(it) == 9 and it.frame_size == (16, 12) and it.position == 0
        got = np.stack(list(it))
        assert got.dtype == np.float32 and np.array_equal(got, eo.read_stream(tmp_path / name)), name
        assert it.position == 9 and next(iter(it), None) is None
    dcm = repo / "oct-core/tests/data/dicom/ivoct_processing.dcm"
    assert np.array_equal(np.stack(list(eo.frames(dcm))), eo.read_stream(dcm))
    bad = a.astype(np.float32)
    bad[4, 3, 2] = np.nan
    np.save(tmp_path / "nan.npy", bad)
    it = eo.frames(tmp_path / "nan.npy")
    for _ in range(4):
        next(it)
    with pytest.raises(ValueError, match=r"\(4, 3, 2\)"):
        next(it)
