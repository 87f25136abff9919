"""The files of a cache entry that code outside its stage reads (the stage that writes each is named)."""
from __future__ import annotations

METRICS, SCENES = "metrics.json", "scenes.json"  # every evaluating stage: its scalars, its per-scene table
FIGURE = "whatif.png"  # label (selfd/stages/label.py): Fig. 3's what-if plans, for labelers with what-ifs
RECORDS = "records"  # closed_loop: the recorded episodes' folder; its index is records/records.json
