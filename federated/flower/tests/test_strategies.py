"""The Flower server's update checks (`check_reply`, `CheckedFedAvg`) and its FedAvg
against the Rust one (`fed-client aggregate`). Run by `federated/flower/ci/run.sh`:

    FED_CLIENT=target/debug/fed-client target/flwr-venv/bin/python -m pytest -q federated/flower/tests
"""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from flwr.app import Array, ArrayRecord, Message, MetricRecord, RecordDict
from flwr.common import Metadata

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from acenet_fl.strategies import MAX_WEIGHT_MAGNITUDE, CheckedFedAvg, check_reply  # noqa: E402

EXPECTED = {"fuse.weight": (2, 3), "head.bias": (2,)}


def arrays(**tensors) -> ArrayRecord:
    return ArrayRecord({k.replace("__", "."): Array(np.ascontiguousarray(v)) for k, v in tensors.items()})


def honest(scale=1.0):
    return {"fuse__weight": np.full((2, 3), scale, np.float32), "head__bias": np.full(2, -scale, np.float32)}


def content(tensors: dict, n=10) -> RecordDict:
    return RecordDict({"arrays": arrays(**tensors), "metrics": MetricRecord({"num-examples": n})})


def reply(node: int, tensors: dict, n=10) -> Message:
    md = Metadata(run_id=1, message_id=f"m{node}", src_node_id=node, dst_node_id=0, reply_to_message_id="r",
                  group_id="1", created_at=time.time(), ttl=60.0, message_type="train")
    return Message(content(tensors, n), metadata=md)


def why(tensors: dict, n=10):
    return check_reply(content(tensors, n), EXPECTED, "arrays", "num-examples")


def with_(name, value):
    t = honest()
    t[name] = value
    return t


BAD = {
    "nan": (with_("fuse__weight", np.array([[np.nan, 0, 0], [0, 0, 0]], np.float32)), 10, "non-finite"),
    "inf": (with_("head__bias", np.array([np.inf, 0], np.float32)), 10, "non-finite"),
    "huge": (with_("head__bias", np.array([3e38, 0], np.float32)), 10, "above"),
    "shape": (with_("fuse__weight", np.zeros((3, 2), np.float32)), 10, "shape"),
    "dtype": (with_("fuse__weight", np.zeros((2, 3), np.float64)), 10, "float64"),
    "extra": ({**honest(), "backbone__stem": np.zeros(1, np.float32)}, 10, "not expected"),
    "missing": ({"fuse__weight": np.zeros((2, 3), np.float32)}, 10, "missing"),
    "zero weight": (honest(), 0, "num-examples"),
    "negative weight": (honest(), -5, "num-examples"),
}


def test_an_honest_update_passes_the_checks():
    assert why(honest()) is None
    # At the magnitude limit is a weight like any other.
    assert why(with_("head__bias", np.array([MAX_WEIGHT_MAGNITUDE, -MAX_WEIGHT_MAGNITUDE], np.float32))) is None


@pytest.mark.parametrize("case", sorted(BAD))
def test_each_bad_update_is_refused_naming_what_is_wrong(case):
    tensors, n, needle = BAD[case]
    reason = why(tensors, n)
    assert reason is not None and needle in reason, f"{case}: {reason}"


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_update_is_dropped_and_the_honest_one_still_averaged(case):
    tensors, n, _ = BAD[case]
    agg, _ = CheckedFedAvg(EXPECTED).aggregate_train(1, [reply(1, honest(2.0), 10), reply(2, tensors, n)])
    assert agg is not None
    np.testing.assert_array_equal(agg["fuse.weight"].numpy(), np.full((2, 3), 2.0, np.float32))
    np.testing.assert_array_equal(agg["head.bias"].numpy(), np.full(2, -2.0, np.float32))


def test_fedavg_weights_by_sample_count():
    agg, _ = CheckedFedAvg(EXPECTED).aggregate_train(1, [reply(1, honest(1.0), 1), reply(2, honest(5.0), 3)])
    np.testing.assert_allclose(agg["fuse.weight"].numpy(), 4.0, rtol=1e-6)


def write_folder(d: Path, tensors: dict[str, np.ndarray]) -> None:
    d.mkdir(parents=True)
    index = {"format": "oct-acenet weights 1",
             "tensors": [{"name": k, "shape": list(v.shape)} for k, v in tensors.items()]}
    (d / "index.json").write_text(json.dumps(index))
    for k, v in tensors.items():
        np.save(d / f"{k}.npy", v.astype(np.float32))


def test_python_and_rust_fedavg_agree_on_random_rounds(tmp_path):
    exe = os.environ.get("FED_CLIENT")
    if not exe:
        pytest.skip("FED_CLIENT is not set (federated/flower/ci/run.sh sets it to the fed-client binary)")
    rng = np.random.default_rng(7)
    for draw in range(12):
        sites = int(rng.integers(2, 5))
        ups = [({"fuse.weight": rng.normal(0, 10, (2, 3)).astype(np.float32),
                 "head.bias": rng.normal(0, 10, 2).astype(np.float32)}, int(10 ** rng.integers(0, 6)))
               for _ in range(sites)]
        root = tmp_path / f"d{draw}"
        write_folder(root / "global", {k: np.zeros(s, np.float32) for k, s in
                                       {"fuse.weight": (2, 3), "head.bias": (2,)}.items()})
        args = [exe, "aggregate", "--global", str(root / "global"), "--out", str(root / "out")]
        for i, (t, n) in enumerate(ups):
            write_folder(root / f"u{i}", t)
            args += ["--update", f"{root / f'u{i}'}:{n}"]
        r = subprocess.run(args, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        msgs = [reply(i + 1, {k.replace(".", "__"): v for k, v in t.items()}, n) for i, (t, n) in enumerate(ups)]
        py, _ = CheckedFedAvg(EXPECTED).aggregate_train(1, msgs)
        for name in EXPECTED:
            rust = np.load(root / "out" / f"{name}.npy")
            np.testing.assert_allclose(py[name].numpy(), rust, rtol=1e-5, atol=1e-5,
                                       err_msg=f"draw {draw}, tensor {name}, counts {[n for _, n in ups]}")
