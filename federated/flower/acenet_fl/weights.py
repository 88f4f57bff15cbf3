"""Weight folders (``index.json`` + one ``<name>.npy`` per tensor, the format of
``oct_acenet::federated::Weights``) <-> Flower ``ArrayRecord``."""

import json
import re
from pathlib import Path

import numpy as np
from flwr.app import Array, ArrayRecord

INDEX_FORMAT = "oct-acenet weights 1"
# What never leaves a site in PartialFed rounds (oct_acenet::federated::Partition::default):
# the backbone (ACE-Net's "top model") and every BatchNorm running statistic.
LOCAL_PREFIXES = ("backbone.",)
LOCAL_SUFFIXES = (".running_mean", ".running_var")
_NAME = re.compile(r"^[A-Za-z0-9_\-]+(\.[A-Za-z0-9_\-]+)*$")


def is_local(name: str) -> bool:
    return any(name.startswith(p) for p in LOCAL_PREFIXES) or any(name.endswith(s) for s in LOCAL_SUFFIXES)


def check_name(name: str) -> None:
    if len(name) > 200 or not _NAME.match(name):
        raise ValueError(f"tensor name {name!r} is not a module path")


def read_folder(folder: Path) -> ArrayRecord:
    """Reads a weights folder into an ArrayRecord, in index order (f32 only)."""
    index = json.loads((folder / "index.json").read_text())
    if index.get("format") != INDEX_FORMAT:
        raise ValueError(f"{folder}: format {index.get('format')!r}, expected {INDEX_FORMAT!r}")
    arrays = {}
    for spec in index["tensors"]:
        name = spec["name"]
        check_name(name)
        a = np.load(folder / f"{name}.npy", allow_pickle=False)
        if a.dtype != np.float32 or list(a.shape) != list(spec["shape"]):
            raise ValueError(f"{folder}/{name}.npy: {a.dtype} {a.shape}, index says f32 {spec['shape']}")
        arrays[name] = Array(np.ascontiguousarray(a))
    return ArrayRecord(arrays)


def write_folder(record: ArrayRecord, folder: Path) -> None:
    """Writes an ArrayRecord as a weights folder (refuses to replace one)."""
    folder.mkdir(parents=True, exist_ok=False)
    specs = []
    for name, arr in record.items():
        check_name(name)
        a = arr.numpy()
        if a.dtype != np.float32:
            raise ValueError(f"tensor {name!r} is {a.dtype}; ACE-Net weights are float32")
        np.save(folder / f"{name}.npy", np.ascontiguousarray(a), allow_pickle=False)
        specs.append({"name": name, "shape": list(a.shape)})
    (folder / "index.json").write_text(json.dumps({"format": INDEX_FORMAT, "tensors": specs}, indent=1))


def shared_only(record: ArrayRecord) -> ArrayRecord:
    """The shared ("bottom model") tensors of a record."""
    return ArrayRecord({k: v for k, v in record.items() if not is_local(k)})
