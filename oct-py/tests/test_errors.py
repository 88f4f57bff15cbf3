"""Bad input raises the exception of its kind, with the Rust message."""

import numpy as np
import pytest

import endoscopic_oct as eo


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((96, 64), np.int64), "dtype int64 is not supported"),
        (np.zeros((96, 64), np.complex64), "dtype complex64 is not supported"),
        (np.zeros((2, 96, 64), np.float32), r"expected a 2-D frame \(n_alines, depth\), got shape \(2, 96, 64\)"),
        (np.zeros(96, np.float32), r"got shape \(96,\)"),
        ([[0.0] * 64] * 96, "expected a NumPy array, got list"),
    ],
)
def test_push_refuses_bad_arrays(bad, match):
    with pytest.raises(ValueError, match=match):
        eo.Stabilizer().push(bad)


def test_non_finite_pixels_are_refused_with_their_place(fixtures):
    frame = fixtures["video"][0].copy()
    frame[5, 7] = np.nan
    with pytest.raises(ValueError, match="non-finite|NaN"):
        eo.Stabilizer().push(frame)
    with pytest.raises(ValueError, match="frame 0") as e:
        eo.segment(frame, model="classical")
    assert "5" in str(e.value) and "7" in str(e.value)


def test_a_changed_frame_shape_is_refused(fixtures):
    stab = eo.Stabilizer()
    stab.push(fixtures["video"][0])
    with pytest.raises(ValueError):
        stab.push(fixtures["video"][0][:, :32])
    # The stabiliser still works after the refusal.
    assert stab.push(fixtures["video"][1]).index == 1


def test_stream_errors_name_the_frame(fixtures):
    v = fixtures["video"].copy()
    v[2, 0, 0] = np.inf
    with pytest.raises(ValueError, match="frame 2"):
        eo.Stabilizer().correct_stream(v)


def test_unknown_names_are_refused():
    with pytest.raises(ValueError, match="estimator 'fast'"):
        eo.Stabilizer(estimator="fast")
    with pytest.raises(ValueError, match="rotation 'best'"):
        eo.Stabilizer(rotation="best")
    with pytest.raises(ValueError, match="`model` = nope: one of oct, ivus"):
        eo.Segmenter("nope")
    with pytest.raises(ValueError, match="style"):
        eo.simulate_catheter(style="dreamy")
    with pytest.raises(ValueError, match="drive 'crane'"):
        eo.ContactController(drive="crane")


def test_parameter_errors_carry_the_rust_message():
    with pytest.raises(ValueError, match="patch"):
        eo.Stabilizer(patch=0)
    with pytest.raises(ValueError, match="every size must be at least 1"):
        eo.nurd_video(frames=0)
    with pytest.raises(ValueError, match="more than"):
        eo.simulate_catheter(frames=100000, n_alines=1024, depth=1024)


def test_file_errors(tmp_path):
    with pytest.raises(OSError, match="missing.npy"):
        eo.read_stream(tmp_path / "missing.npy")
    junk = tmp_path / "junk.npy"
    junk.write_bytes(b"not an npy file at all")
    with pytest.raises(eo.OctError, match="junk.npy"):
        eo.read_stream(junk)
    with pytest.raises(eo.OctError):
        eo.read_dicom(junk)


def test_kinematics_errors():
    arm = eo.ContinuumModel("arm")
    with pytest.raises(ValueError, match="expected 3 values, got 2"):
        arm.forward([0.1, 0.2])
    with pytest.raises(ValueError):
        arm.forward([0.1, float("nan"), 0.0])
    with pytest.raises(ValueError, match="tip_force"):
        eo.ContinuumModel("endoscope", tip_force=0.1)


def test_controller_refuses_missing_objects():
    ctrl = eo.ContactController()
    s = np.zeros((1, 3, 50), np.float32)
    with pytest.raises(ValueError, match="tissue|sheath"):
        ctrl.step(s, ["sheath"], 0.1, 0.03, 0.01)
    with pytest.raises(ValueError, match="object names"):
        ctrl.step(s, ["sheath", "tissue"], 0.1, 0.03, 0.01)
