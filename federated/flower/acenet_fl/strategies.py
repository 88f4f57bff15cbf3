"""Flower's own FedAvg, with the update checks of ``oct_acenet::federated::validate_update``,
and PartialFed-fix: the same average over the shared tensor names only."""

from collections.abc import Iterable
from logging import WARNING

import numpy as np
from flwr.app import ArrayRecord, Message, MetricRecord, RecordDict
from flwr.common.logger import log
from flwr.serverapp.strategy import FedAvg

from .weights import is_local

#: Largest weight magnitude an update may hold: `oct_acenet::federated::MAX_WEIGHT_MAGNITUDE`
#: (no trained float32 weight of the network reaches it; 3e38 poisons the average).
MAX_WEIGHT_MAGNITUDE = 1e6


def check_reply(content: RecordDict, expected: dict[str, tuple], key: str, weight_key: str) -> str | None:
    """Why a reply cannot be averaged (naming the tensor), or None."""
    arrays = content.array_records.get(key)
    if arrays is None:
        return "no ArrayRecord"
    metrics = next(iter(content.metric_records.values()), None)
    if metrics is None or float(metrics.get(weight_key, 0)) <= 0:
        return f"no positive `{weight_key}`"
    for name, shape in expected.items():
        if name not in arrays:
            return f"tensor `{name}` missing"
        a = arrays[name].numpy()
        if a.dtype != np.float32:
            return f"tensor `{name}` is {a.dtype}, expected float32"
        if tuple(a.shape) != shape:
            return f"tensor `{name}` has shape {a.shape}, expected {shape}"
        if not np.isfinite(a).all():
            return f"tensor `{name}` has non-finite values"
        if a.size and float(np.abs(a).max()) > MAX_WEIGHT_MAGNITUDE:
            return f"tensor `{name}` holds {float(np.abs(a).max()):e}, above {MAX_WEIGHT_MAGNITUDE:e} in magnitude"
    extra = [n for n in arrays.keys() if n not in expected]
    if extra:
        return f"tensor `{extra[0]}` not expected in this round"
    return None


class CheckedFedAvg(FedAvg):
    """FedAvg (eq. 3.5, Flower's implementation) that first refuses bad updates by node
    and tensor; the other nodes' updates are still averaged."""

    def __init__(self, expected: dict[str, tuple], **kwargs):
        super().__init__(**kwargs)
        self.expected = expected

    def keep(self, replies: Iterable[Message]) -> list[Message]:
        kept = []
        for msg in replies:
            if msg.has_error():
                kept.append(msg)  # FedAvg logs and skips these itself
                continue
            why = check_reply(msg.content, self.expected, self.arrayrecord_key, self.weighted_by_key)
            if why is None:
                kept.append(msg)
            else:
                log(WARNING, "update from node %s refused: %s", msg.metadata.src_node_id, why)
        return kept

    def aggregate_train(
        self, server_round: int, replies: Iterable[Message]
    ) -> tuple[ArrayRecord | None, MetricRecord | None]:
        return super().aggregate_train(server_round, self.keep(list(replies)))


class PartialFed(CheckedFedAvg):
    """PartialFed-fix (sec. 3.5.2): only the shared tensors are sent, expected back and
    averaged; each site's backbone stays where it was trained."""

    def __init__(self, expected: dict[str, tuple], **kwargs):
        shared = {k: v for k, v in expected.items() if not is_local(k)}
        super().__init__(shared, **kwargs)

    def configure_train(self, server_round, arrays, config, grid):
        shared = ArrayRecord({k: v for k, v in arrays.items() if not is_local(k)})
        return super().configure_train(server_round, shared, config, grid)

    def configure_evaluate(self, server_round, arrays, config, grid):
        shared = ArrayRecord({k: v for k, v in arrays.items() if not is_local(k)})
        return super().configure_evaluate(server_round, shared, config, grid)
