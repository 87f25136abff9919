"""The prepared-sample store: frame shards, index.parquet, agents.npy, manifest.json
(docs/ARCHITECTURE.md, Stores). `format` says what the files hold, `writer` writes a store
atomically, `reader` opens one. Everything is importable from here, as before the split.
"""
from selfd.data.store.format import (AGENTS, COUNTED, FORMAT, INDEX, LAYOUT_COLUMNS, MANIFEST, META_TYPES, NF,
                                     SHARD_SUFFIX, ContentHash, column_dtypes, waypoint_columns)
from selfd.data.store.reader import Store, is_complete
from selfd.data.store.writer import StoreWriter, remove_stale_temps
from selfd.data.store.writer import _fsync, _install  # noqa: F401  (pseudo.py writes its files the same way)

__all__ = ["AGENTS", "COUNTED", "FORMAT", "INDEX", "LAYOUT_COLUMNS", "MANIFEST", "META_TYPES", "NF", "SHARD_SUFFIX",
           "ContentHash", "Store", "StoreWriter", "column_dtypes", "is_complete", "remove_stale_temps",
           "waypoint_columns"]
