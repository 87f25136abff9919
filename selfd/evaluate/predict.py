"""Run a planner over a dataset (protocol batches) and collect its plans as numpy arrays."""
from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import DataLoader
from tqdm import tqdm

from selfd.core.device import resolve_device
from selfd.data.dataset import dataset_label
from selfd.errors import SelfdError


def predict(model: torch.nn.Module, dataset, batch_size: int = 64, device: str = "auto",
            num_workers: int = 0) -> dict[str, np.ndarray]:
    """{"waypoints" (N, K, 2), "quality" (N,) = sigmoid(quality_logit), "index" (N,)} in dataset order.

    The model runs in eval mode under inference_mode; its train/eval mode is restored after.
    """
    if len(dataset) == 0:
        raise SelfdError(f"{dataset_label(dataset, 'dataset')}: nothing to predict, the dataset is empty")
    dev = resolve_device(device)
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=num_workers,
                        pin_memory=dev.type == "cuda")
    was_training = model.training
    model.to(dev).eval()
    parts: dict[str, list[np.ndarray]] = {"waypoints": [], "quality": [], "index": []}
    try:
        with torch.inference_mode():
            for batch in tqdm(loader, desc="predict", disable=None, leave=False):
                out = model(*(batch[k].to(dev, non_blocking=True) for k in ("image", "speed", "command")))
                parts["waypoints"].append(out["waypoints"].float().cpu().numpy())
                parts["quality"].append(torch.sigmoid(out["quality_logit"].float()).cpu().numpy())
                parts["index"].append(batch["index"].numpy())
    finally:
        model.train(was_training)
    return {k: np.concatenate(v) for k, v in parts.items()}
