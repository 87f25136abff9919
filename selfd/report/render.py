"""Grids as Markdown and LaTeX (pandas), with the header line and the setting notes."""
from __future__ import annotations

import math
import re
from collections import Counter
from dataclasses import dataclass
from typing import Callable

import pandas as pd

from selfd.report.aggregate import family
from selfd.report.grid import Grid
from selfd.report.layouts import column_label, row_label
from selfd.report.table_conf import CLOSED_LOOP_KNOBS, TableSpec

# the params that say how far a run is scaled down (the profile's knobs)
_SETTING_KEY = re.compile(r"(.*\.)?(image_size|backbone|scale|epochs|batch_size|web_hours|samples(\.\w+)?)")
_TEX_SPECIAL = {"&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_", "{": r"\{", "}": r"\}",
                "~": r"\textasciitilde{}", "^": r"\textasciicircum{}", "\\": r"\textbackslash{}"}
PAPER_SETTING = "400x225 images, ResNet-34, batch 96, 128 epochs, the full datasets"


def tex_escape(text: str) -> str:
    return "".join(_TEX_SPECIAL.get(ch, ch) for ch in str(text))


@dataclass(frozen=True)
class Style:
    bold: Callable[[str], str]
    pm: str
    dash: str
    escape: Callable[[str], str]


MARKDOWN = Style(lambda s: f"**{s}**", " ± ", "–", lambda s: str(s).replace("|", r"\|"))
LATEX = Style(lambda s: f"\\textbf{{{s}}}", r" $\pm$ ", "--", tex_escape)


def number(value: float, metric: str, counts: bool) -> str:
    if counts:
        return f"{value:.0f}" if float(value).is_integer() else f"{value:.1f}"
    return f"{value:.2f}"


def ours_text(stat, metric: str, counts: bool, style: Style, best: bool) -> str:
    """mean ± std (std only with more than one seed), bold where best; a dash without runs."""
    if stat is None:
        return style.dash
    mean, std, n = stat
    text = number(mean, metric, counts)
    if n > 1 and not math.isnan(std):
        text += style.pm + number(std, metric, counts and float(std).is_integer())
    return style.bold(text) if best else text


def paper_text(grid: Grid, row, column, spec: TableSpec, style: Style) -> str:
    paper = grid.paper.get((row, column))
    return style.dash if paper is None else number(paper, column[2], spec.counts)


def our_text(grid: Grid, row, column, spec: TableSpec, style: Style) -> str:
    return ours_text(grid.ours.get((row, column)), column[2], spec.counts, style, (row, column) in grid.best)


def flag_frame(grid: Grid, flags: pd.DataFrame, style: Style) -> pd.DataFrame:
    """The row descriptors (Table 1's Command / Speed) of the grid's rows, a dash where unknown."""
    if flags.empty:
        return pd.DataFrame(index=range(len(grid.rows)))
    return flags.reindex(list(grid.rows)).fillna(style.dash).reset_index(drop=True).rename(columns=style.escape)


def grid_frame(grid: Grid, spec: TableSpec, flags: pd.DataFrame, style: Style, with_ours=True) -> pd.DataFrame:
    """Cells "ours (paper)"; with_ours=False gives the paper's numbers alone."""
    table = {}
    for column in grid.columns:
        cells = [paper_text(grid, row, column, spec, style) for row in grid.rows]
        if with_ours:
            cells = [f"{our_text(grid, row, column, spec, style)} ({p})" for row, p in zip(grid.rows, cells)]
        table[style.escape(column_label(column, spec.counts) + ("" if with_ours else " (paper)"))] = cells
    frame = pd.concat([flag_frame(grid, flags, style), pd.DataFrame(table)], axis=1)
    frame.index = [style.escape(row_label(r, spec)) for r in grid.rows]
    frame.index.name = "row"
    return frame


def seed_text(runs: pd.DataFrame) -> str:
    seeds = runs.get("tags.seed", pd.Series(dtype=str)).dropna().unique().tolist()
    seeds = sorted(map(str, seeds), key=lambda s: (len(s), s))  # "2" before "10"
    return ", ".join(seeds) or "none (unseeded)"


def header_line(profile: str, data: str, runs: pd.DataFrame) -> str:
    return f"profile {profile} · data {data} · seeds {seed_text(runs)} · runs {len(runs)}"


def setting_details(runs: pd.DataFrame, skip: tuple[str, ...] = CLOSED_LOOP_KNOBS) -> str:
    """The scale params of these runs, e.g. "profile.backbone=resnet18, profile.epochs=8";
    the profile's own keys when the runs have them, less those under a prefix in `skip` (the
    table's setting_skip: the closed-loop knobs mean nothing to an open-loop table)."""
    keys = [c[len("params."):] for c in sorted(runs.columns) if c.startswith("params.")]
    keys = [k for k in keys if _SETTING_KEY.fullmatch(k)]
    keys = [k for k in keys if k.startswith("profile.")] or keys
    keys = [k for k in keys if not k.startswith(tuple(skip))]
    found = []
    for key in keys[:10]:
        values = sorted(map(str, runs[f"params.{key}"].dropna().unique()), key=_numeric_first)
        found.append(f"{key}={'|'.join(values)}")
    return ", ".join(found)


def _numeric_first(value: str) -> tuple:
    """Sort key: numbers by value (1.0 < 3.0 < 10.0), then other strings by text."""
    try:
        return (0, float(value), value)
    except ValueError:
        return (1, 0.0, value)


def _values(runs: pd.DataFrame, key: str) -> set[str]:
    return set(runs.get(f"params.{key}", pd.Series(dtype=str)).dropna().map(str)) - {"None", "null", ""}


def departures(runs: pd.DataFrame) -> list[str]:
    """The recipe's departures from the paper's (Appendix A.1) that these runs' params show;
    none where their stages evaluate no planner (Table 7's statistics)."""
    stages = [c for c in runs.columns if c.startswith("tags.stage.")]
    if stages and not any(c.startswith("tags.stage.evaluate") for c in stages):
        return []
    found = []
    if schedules := _values(runs, "train.lr_schedule") - {"constant"}:
        found.append(f"the learning rate decays on a {'/'.join(sorted(schedules))} schedule (the paper states none)")
    jitter = [f"{k} {'/'.join(sorted(v))}" for k in ("zoom", "shift")
              if (v := _values(runs, f"train.augment.{k}") - {"0.0", "0"})]
    if jitter:
        found.append(f"training images get rig jitter ({', '.join(jitter)}: focal length and pitch; ours, "
                     "never for a model with a known camera: CIL, the closed loop's planners)")
    if "params.model.pretrained" in runs and not _values(runs, "model.pretrained"):
        found.append("the backbone starts from random weights (the paper: ImageNet)")
    return found


def setting_notes(profile: str, data: str, runs: pd.DataFrame,
                  skip: tuple[str, ...] = CLOSED_LOOP_KNOBS) -> list[str]:
    """Warnings that keep our numbers from being mistaken for the paper's."""
    notes = []
    if profile != "paper":
        details = setting_details(runs, skip)
        notes.append(f"Scaled-down setting: profile {profile}{f' ({details})' if details else ''}. "
                     "Image size, backbone and sample counts are smaller than the paper's "
                     f"({PAPER_SETTING}); these numbers must not be mistaken for the paper's.")
    if found := departures(runs):
        notes.append(f"Departures from the paper's recipe: {'; '.join(found)}.")
    notes += [note for note in (cpu_note(runs), version_note(runs)) if note]
    if family(data) == "synthetic":
        notes.append(f"Data: the embedded synthetic world (draw {data.split()[-1]}: data.seed) stands in for the real datasets "
                     "(its presets carry their names); these are not nuScenes/Argoverse/Waymo numbers.")
    elif data == "real":
        roots = real_roots(runs)
        notes.append(f"Data: real datasets read from {roots or 'roots not recorded in these runs'}.")
    else:
        notes.append(f"Data family {data}: not the paper's datasets.")
    return notes


def blind_note(runs: pd.DataFrame, row: str = "blind") -> str:
    """Which member of the blind family won in each seed and every candidate's mean
    cross-validated ADE (metrics blind/chosen/<member> and blind/cv/<candidate>), or ""."""
    mine = runs[runs["tags.row"] == row] if "tags.row" in runs else runs.iloc[:0]
    chosen = mine.filter(like="metrics.blind/chosen/").notna()
    cv = mine.filter(like="metrics.blind/cv/").mean().dropna().sort_values()
    if chosen.empty or not chosen.any().any() or cv.empty:
        return ""
    won = chosen.sum()[lambda n: n > 0].sort_values(ascending=False)
    wins = ", ".join(f"{c.rsplit('/', 1)[1]} in {int(n)} seed(s)" for c, n in won.items())
    scores = ", ".join(f"{c.rsplit('/', 1)[1]} {v:.3f}" for c, v in cv.items())
    return (f"Blind control ({row}): in each seed the member of its family with the lowest 5-fold "
            f"scene-grouped cross-validated ADE on the source's train split (never a val split): {wins}. "
            f"Mean CV ADE (m) per candidate: {scores}.")


def cpu_note(runs: pd.DataFrame) -> str:
    """A warning where these runs' stages were computed on more than one CPU model (their tags
    stage_cpus): the same stage key trains other weights on another CPU, so rows paired across
    CPUs differ by that too. Runs exported before the tag existed are not counted."""
    per_run = runs.get("tags.stage_cpus", pd.Series(dtype=str)).dropna()
    counts = Counter(cpu for v in per_run for cpu in set(str(v).split(",")) - {"unknown", ""})
    if len(counts) < 2:
        return ""
    listed = ", ".join(f"{cpu} ({n} run{'s' * (n != 1)})" for cpu, n in sorted(counts.items()))
    return (f"Stages computed on {len(counts)} CPU models: {listed}. The same stage key trains other "
            "weights on another CPU (about one seed's spread: docs/ARCHITECTURE.md, the stage cache), "
            "so rows paired across them carry that difference too.")


def version_note(runs: pd.DataFrame) -> str:
    """A warning where these runs were computed with more than one version of a stage (their tags
    stage_versions): a version changes what the stage computes (selfd/stages/versions.py), so rows
    paired across versions differ by that too. Runs exported before the tag are not counted."""
    per_run = runs.get("tags.stage_versions", pd.Series(dtype=str)).dropna()
    versions: dict[str, Counter] = {}
    for value in per_run:
        for part in filter(None, str(value).split(",")):
            stage, _, version = part.partition("=")
            versions.setdefault(stage, Counter())[version] += 1
    mixed = {stage: c for stage, c in sorted(versions.items()) if len(c) > 1}
    if not mixed:
        return ""
    listed = "; ".join(f"{stage} " + ", ".join(f"v{v} ({n} run{'s' * (n != 1)})" for v, n in sorted(c.items()))
                       for stage, c in mixed.items())
    return (f"Runs computed with several versions of a stage: {listed}. A version changes what the stage "
            "computes (selfd/stages/versions.py), so rows paired across versions carry that difference too.")


def real_roots(runs: pd.DataFrame) -> str:
    """ "nuscenes=/data/ns, waymo=/data/wo": the dataset roots these runs set (data.roots.*, and
    data.val_roots.* where it differs)."""
    found = {}
    for column in sorted(c for c in runs.columns if re.fullmatch(r"params\.data\.(val_)?roots\.\w+", c)):
        name = column[len("params.data."):].removeprefix("roots.")
        values = sorted({str(v) for v in runs[column].dropna()} - {"None", "null", ""})
        if values and values != found.get(name.removeprefix("val_roots.")):
            found[name] = values
    return ", ".join(f"{name}={'|'.join(values)}" for name, values in found.items())


def legend(spec: TableSpec) -> str:
    if spec.counts:
        return "Each cell: ours (paper), counted from the prepared data."
    return ("Each cell: ours (paper). Ours: mean ± std over seeds (std only with more than one seed); "
            "best of ours per column in bold: lower is better for ADE, FDE (m), Coll. and Off-road (%: of "
            "plans that collide, of predicted waypoints off the drivable surface), higher for SR and RC (%).")
