"""endoscopic_oct.Pipeline: the live loop from Python, simulated and replayed."""

import json

import numpy as np
import pytest

import endoscopic_oct as eo


def test_closed_loop_session_with_a_callback_and_a_recording(tmp_path):
    seen = []
    rec = tmp_path / "session"
    summary = eo.Pipeline("sim", frames=120, record=rec).run(on_frame=seen.append)
    assert summary["frames_in"] == 120 and summary["commands"] == 120
    assert len(seen) == 120 and [r["index"] for r in seen] == list(range(120))
    assert all(r["command"]["mode"] in {"track", "hold", "back-off", "force-limit"} for r in seen)
    m = summary["control_metrics"]
    assert 0.0 <= m["visible_rate"] <= 1.0 and m["force_mean_mn"] >= 0.0
    manifest = json.loads((rec / "manifest.json").read_text())
    assert manifest["complete"] is True
    corrected = np.load(rec / "corrected.npy")
    assert corrected.shape == (120, 256, 256) and np.load(rec / "raw.npy").shape == corrected.shape

    # The recording replays through the loop (commands to a dry-run robot).
    again = eo.Pipeline(str(rec), rate=None).run()
    assert again["frames_in"] == 120


def test_a_callback_error_reaches_the_caller():
    def boom(record):
        raise RuntimeError("stop at frame %d" % record["index"])

    with pytest.raises(RuntimeError, match="stop at frame 0"):
        eo.Pipeline("sim", frames=20).run(on_frame=boom)


def test_bad_settings_are_value_errors(tmp_path):
    with pytest.raises(ValueError, match="segment"):
        eo.Pipeline("sim", segment="sideways")
    with pytest.raises(ValueError, match="rate"):
        eo.Pipeline("sim", rate=-1.0)
    with pytest.raises(ValueError, match="tissue_speed"):
        eo.Pipeline("sim", tissue_speed=0.0)
    with pytest.raises(ValueError, match="replay path"):
        eo.Pipeline(str(tmp_path / "nothing.txt")).run()
    p = eo.Pipeline("sim", frames=5)
    p.run()
    with pytest.raises(ValueError, match="has run"):
        p.run()
