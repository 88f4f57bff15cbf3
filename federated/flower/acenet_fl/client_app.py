"""ClientApp: hands the received arrays to the site's Rust trainer and returns what it
sends back. Images, the backbone in PartialFed rounds, and the optimizer state never leave
the site folder.

Node config (``flower-supernode --node-config``):
``site-dir`` (the site's private folder), ``task`` (``oct`` or ``ivus``), and optionally
``fed-client`` (the binary, default on PATH), ``seed``, ``train-size``, ``test-size``,
``batch``, ``tiny`` (``true`` for the tiny test network)."""

import json
import subprocess
from pathlib import Path

from flwr.app import ArrayRecord, Context, Message, MetricRecord, RecordDict
from flwr.clientapp import ClientApp

from .weights import read_folder, write_folder

app = ClientApp()


def _node(context: Context) -> dict:
    nc = context.node_config
    if "site-dir" not in nc or "task" not in nc:
        raise ValueError("node config needs site-dir and task (e.g. --node-config 'site-dir=\"/srv/site\" task=\"oct\"')")
    return {
        "site_dir": Path(str(nc["site-dir"])),
        "task": str(nc["task"]),
        "bin": str(nc.get("fed-client", "fed-client")),
        "seed": str(nc.get("seed", 1)),
        "train_size": str(nc.get("train-size", 96)),
        "test_size": str(nc.get("test-size", 24)),
        "batch": str(nc.get("batch", 8)),
        "tiny": str(nc.get("tiny", "false")).lower() == "true",
    }


def _round_dir(node: dict, msg: Message, kind: str) -> tuple[Path, str, int]:
    config = msg.content["config"]
    rnd = int(config["server-round"]) + int(config.get("round-offset", 0))
    part = str(config["part"])
    if part not in ("all", "shared"):
        raise ValueError(f"part {part!r}")
    d = node["site_dir"] / "rounds" / f"{kind}-r{rnd}"
    d.mkdir(parents=True, exist_ok=False)
    return d, part, int(config.get("local-epochs", 1))


@app.train()
def train(msg: Message, context: Context) -> Message:
    node = _node(context)
    d, part, epochs = _round_dir(node, msg, "train")
    write_folder(msg.content["arrays"], d / "received")
    cmd = [node["bin"], "train", "--site-dir", str(node["site_dir"]), "--task", node["task"],
           "--received", str(d / "received"), "--part", part, "--out", str(d / "returned"),
           "--local-epochs", str(epochs), "--seed", node["seed"], "--train-size", node["train_size"],
           "--test-size", node["test_size"], "--batch", node["batch"], "--log", str(d)]
    if node["tiny"]:
        cmd.append("--tiny")
    subprocess.run(cmd, check=True, timeout=3600)
    meta = json.loads((d / "returned" / "update.json").read_text())
    metrics = MetricRecord({
        "num-examples": int(meta["num-examples"]),
        "loss": float(meta["loss_total"]),
        "coord-px": float(meta["loss_coord_px"]),
        "pixel": float(meta["loss_pixel"]),
    })
    content = RecordDict({"arrays": read_folder(d / "returned"), "metrics": metrics})
    return Message(content=content, reply_to=msg)


@app.evaluate()
def evaluate(msg: Message, context: Context) -> Message:
    node = _node(context)
    d, part, _ = _round_dir(node, msg, "evaluate")
    write_folder(msg.content["arrays"], d / "received")
    cmd = [node["bin"], "evaluate", "--site-dir", str(node["site_dir"]), "--received", str(d / "received"),
           "--part", part, "--out", str(d / "metrics.json")]
    subprocess.run(cmd, check=True, timeout=3600)
    m = json.loads((d / "metrics.json").read_text())
    metrics = MetricRecord({k: (int(v) if k == "num-examples" else float(v)) for k, v in m.items()})
    return Message(content=RecordDict({"metrics": metrics}), reply_to=msg)
