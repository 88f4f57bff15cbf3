"""ServerApp: FedAvg pre-training rounds, then PartialFed fine-tuning rounds (sec. 3.5.3).

The server never sees an image: it creates the initial model with the Rust ``fed-client``,
averages what the sites return (Flower's FedAvg, weighted by ``num-examples``) and, when
``out-dir`` is set, keeps the global model of every round as a weights folder."""

import subprocess
import tempfile
from logging import INFO
from pathlib import Path

from flwr.app import ArrayRecord, ConfigRecord, Context
from flwr.common.logger import log
from flwr.serverapp import Grid, ServerApp

from .strategies import CheckedFedAvg, PartialFed
from .weights import read_folder, write_folder

app = ServerApp()


def initial_model(fed_client: str, tiny: bool, seed: int) -> ArrayRecord:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "init"
        cmd = [fed_client, "init", "--out", str(out), "--seed", str(seed)] + (["--tiny"] if tiny else [])
        subprocess.run(cmd, check=True, timeout=300)
        return read_folder(out)


@app.main()
def main(grid: Grid, context: Context) -> None:
    rc = context.run_config
    rounds = int(rc["num-server-rounds"])
    strategy = str(rc["strategy"])
    if strategy not in ("fedavg", "partial"):
        raise ValueError(f"strategy {strategy!r}: fedavg or partial")
    pre = rounds if strategy == "fedavg" else min(int(rc["pretrain-rounds"]), rounds)
    out_dir = Path(str(rc["out-dir"])) if str(rc["out-dir"]) else None
    timeout = float(rc["round-timeout"])
    local_epochs = int(rc["local-epochs"])

    arrays = initial_model(str(rc["fed-client"]), bool(rc["tiny"]), int(rc["seed"]))
    expected = {k: tuple(v.shape) for k, v in arrays.items()}
    log(INFO, "initial model: %d tensors; %d FedAvg + %d PartialFed rounds", len(arrays), pre, rounds - pre)
    if out_dir is not None:
        write_folder(arrays, out_dir / "global" / "r0")

    def keeper(offset: int):
        def keep(server_round: int, arrays: ArrayRecord):
            if out_dir is not None and server_round > 0:
                write_folder(arrays, out_dir / "global" / f"r{offset + server_round}")
            return None

        return keep

    common = dict(fraction_train=1.0, fraction_evaluate=1.0, min_train_nodes=2, min_evaluate_nodes=2,
                  min_available_nodes=2)
    if pre > 0:
        fedavg = CheckedFedAvg(expected, **common)
        cfg = {"part": "all", "round-offset": 0, "local-epochs": local_epochs}
        result = fedavg.start(grid=grid, initial_arrays=arrays, num_rounds=pre, timeout=timeout,
                              train_config=ConfigRecord(cfg), evaluate_config=ConfigRecord(cfg),
                              evaluate_fn=keeper(0))
        arrays = result.arrays
    if rounds > pre:
        partial = PartialFed(expected, **common)
        cfg = {"part": "shared", "round-offset": pre, "local-epochs": local_epochs}
        partial.start(grid=grid, initial_arrays=arrays, num_rounds=rounds - pre, timeout=timeout,
                      train_config=ConfigRecord(cfg), evaluate_config=ConfigRecord(cfg),
                      evaluate_fn=keeper(pre))
