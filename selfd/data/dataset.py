"""A torch Dataset over a prepared store: the training/evaluation view of its samples.

Each item is a dict of tensors the default collate batches: agents (variable N) are left
out on purpose; metrics that need them read `Store.agents(index)`.
"""
from __future__ import annotations

from typing import Callable

import numpy as np
import torch
from torch.utils.data import Dataset

from selfd.data.store import Store
from selfd.errors import SelfdError


def dataset_label(dataset, fallback) -> str:
    """What an error message calls `dataset`: its store's path (SampleDataset), else `fallback`."""
    return str(getattr(getattr(dataset, "store", None), "path", None) or fallback)


class SampleDataset(Dataset):
    """Samples of `store` (all, or `indices` in the given order).

    Item: image uint8 3 x H x W, speed float32 [], command int64 [], waypoints float32 K x 2
    (zeros when unlabelled), labelled bool [], index int64 [] (the store row).
    `transform`, if given, maps the item dict to a new dict (e.g. augmentation).
    """

    def __init__(self, store: Store | str, indices=None,
                 transform: Callable[[dict], dict] | None = None):
        self.store = store if isinstance(store, Store) else Store(store)
        n = len(self.store)
        self.indices = np.arange(n, dtype=np.int64) if indices is None else np.asarray(indices, np.int64)
        inside = len(self.indices) == 0 or 0 <= self.indices.min() <= self.indices.max() < n
        if self.indices.ndim != 1 or not inside:
            raise SelfdError(f"{self.store.path}: dataset indices must be a list within 0..{n - 1}")
        self.transform = transform
        # Label tensors built once: per-item torch.tensor() calls would halve the throughput.
        s = self.store
        self._labels = {"speed": torch.from_numpy(s.speeds.copy()),
                        "command": torch.from_numpy(s.commands.copy()),
                        "waypoints": torch.from_numpy(np.nan_to_num(s.waypoints, nan=0.0)),
                        "labelled": torch.from_numpy(s.labelled.copy()),
                        "index": torch.arange(len(s), dtype=torch.int64)}

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, j: int) -> dict:
        i = int(self.indices[j])
        item = {"image": torch.from_numpy(self.store.image(i)).permute(2, 0, 1)}
        item.update((k, v[i].clone()) for k, v in self._labels.items())  # clone: no view of all rows
        return self.transform(item) if self.transform is not None else item
