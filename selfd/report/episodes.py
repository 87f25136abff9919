"""Table 5's recorded episodes in the report (a table whose spec says `episodes: true`): per row,
the mp4 and top-down PNG of a successful and a failed episode (the closed_loop stage's
records.json and files, logged as the cell's artefacts), copied from MLflow into
<report>/<table>/ and linked from <table>.md.

Each row shows its lowest seed's latest run. Without runs in the database (exports only), the
files and the index fetched earlier are kept and linked again.
"""
from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from selfd.core.io import atomic_write
from selfd.evaluate.closed_loop import SITUATION_TEXT
from selfd.evaluate.suites import FAILURE_INDEX, FAILURE_STRIP  # the stage's first failure of each kind
from selfd.tracking import fetch_artifact

INDEX = "records.json"        # the stage's list of recorded episodes, and ours in the table's folder
KINDS = {"video": ".mp4", "topdown": "_topdown.png"}


def _picked(runs: pd.DataFrame) -> list[dict]:
    """Per row, the run of its lowest seed (the latest of those)."""
    runs = runs.assign(seed=pd.to_numeric(runs["tags.seed"], errors="coerce"))
    runs = runs.sort_values(["tags.row", "seed", "start_time"], ascending=[True, True, False])
    return runs.drop_duplicates("tags.row")[["tags.row", "seed", "run_id"]].to_dict("records")


def fetch_records(uri: str, runs: pd.DataFrame, out: Path, folder: str) -> list[dict]:
    """Copy each row's recorded episodes into out/<folder> and write their index there; the index."""
    folder, found = Path(out) / folder, []
    for run in _picked(runs) if not runs.empty else []:
        row, run_id = run["tags.row"], run["run_id"]
        if (index := fetch_artifact(uri, run_id, INDEX, folder / f".{row}-{INDEX}")) is None:
            continue
        for rec in json.loads(index.read_text()):
            names = {k: f"{row}_{rec['kind']}{ext}" for k, ext in KINDS.items()}
            if all(fetch_artifact(uri, run_id, rec[k], folder / name) for k, name in names.items()):
                found.append(rec | names | {"row": row, "seed": int(run["seed"]), "run_id": run_id})
        index.unlink()
        found += _strip(uri, run_id, row, int(run["seed"]), folder)
    if found:
        with atomic_write(folder / INDEX) as f:
            f.write(json.dumps(found, indent=1))
    return found


def _strip(uri: str, run_id: str, row: str, seed: int, folder: Path) -> list[dict]:
    """[the row's failure strip as a record {"kind": "failures", "strip", "episodes"}], or []."""
    listing = fetch_artifact(uri, run_id, FAILURE_INDEX, folder / f".{row}-{FAILURE_INDEX}")
    if listing is None:
        return []
    episodes = json.loads(listing.read_text())["episodes"]
    listing.unlink()
    name = f"{row}_{FAILURE_STRIP}"
    if not episodes or fetch_artifact(uri, run_id, FAILURE_STRIP, folder / name) is None:
        return []
    return [{"kind": "failures", "row": row, "seed": seed, "run_id": run_id, "strip": name, "episodes": episodes}]


def records_section(records: list[dict], folder: str) -> str:
    """Markdown: a line per recorded episode with links to its mp4 and top-down PNG."""
    strips, records = [r for r in records if r["kind"] == "failures"], [r for r in records if r["kind"] != "failures"]
    if not records:
        return ""
    lines = ["## Recorded episodes", "",
             "Per row (its lowest seed), the first successful and the first failed episode in route order: "
             "the camera with the predicted waypoints (mp4) and the route, the path driven and any "
             "collision from above (PNG).", "",
             "| row | episode | outcome | route completion | video | top-down |", "|:--|:--|:--|--:|:--|:--|"]
    for r in records:
        rc = f"{r['route_completion']:.0f} %" if "route_completion" in r else ""
        lines.append(f"| {r['row']} | {r['kind']}: route {r['route']:02d}, {r['weather']}, seed {r['seed']} | "
                     f"{r['outcome']} | {rc} | [mp4]({folder}/{r['video']}) | [png]({folder}/{r['topdown']}) |")
    if strips:
        lines += ["", "The first failed episode of each kind per row (its lowest seed), side by side from above:", ""]
    for r in strips:
        kinds = ", ".join(f"{e['failure']} (route {e['route']:02d}, {e['weather']}, "
                          f"{SITUATION_TEXT.get(e['situation'], e['situation'])})" for e in r["episodes"])
        lines.append(f"- {r['row']}, seed {r['seed']}: [png]({folder}/{r['strip']}): {kinds}")
    return "\n".join(lines) + "\n"


def closed_loop_records(uri: str, runs: pd.DataFrame, db_ids: set[str], out: Path, folder: str) -> str:
    """The recorded-episodes section of a table's page (its files in out/<folder>): fetched from
    the database's runs, else the index fetched by an earlier build."""
    records = fetch_records(uri, runs[runs["run_id"].isin(db_ids)], out, folder) if not runs.empty else []
    kept = Path(out) / folder / INDEX
    if not records and kept.is_file():
        records = json.loads(kept.read_text())
    return records_section(records, folder)
