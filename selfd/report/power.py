"""A table's power section: how finely it resolves its claims' metric per subset, what limits
that (the variance between seeds, between scenes or routes, and what is left), and how many
seeds or scenes would resolve the difference the table is sized for (TableClaims.sized_for).

The paired difference d[seed, scene] of each row against the baseline is split as a two-way
layout without replication: var(seed means) − residual / scenes is the seed component σ²_seed,
likewise σ²_scene, and the residual σ²_rest (for success rates: mostly an episode's own chance).
The report's interval resamples seeds, then scenes (selfd/report/intervals.py), which counts the
residual twice: its variance is about σ²_seed / S + σ²_scene / R + 2 σ²_rest / (S R) over S seeds ×
R scenes (conservative by up to √2 against the true variance of the mean), and the smallest
resolvable difference is twice its square root. The section gives that model's figure beside the
bootstrap's, and the seeds or scenes the model needs for the difference the table is sized for.
A seed costs a training and R episodes, a scene (route) an episode per seed; σ²_seed bounds what
more routes alone can do (docs/ARCHITECTURE.md "Power").
"""
from __future__ import annotations

import math
import statistics

import numpy as np

from selfd.report.claims import TABLE_CLAIMS, is_control, own_targets, resolvable, table_baseline
from selfd.report.intervals import t975
from selfd.report.layouts import METRIC_LABELS, md_section
from selfd.report.paired import TableData, aligned_cells, seed_runs

MAX_SEEDS = 100  # "more than this" beyond
MAX_WORLDS = 50


def components(d: np.ndarray) -> tuple[float, float, float]:
    """(σ²_seed, σ²_scene, σ²_rest) of a (seeds, scenes) matrix, negative estimates as 0."""
    s, r = d.shape
    grand = d.mean()
    rest = d - d.mean(1, keepdims=True) - d.mean(0, keepdims=True) + grand
    ms_rest = float((rest ** 2).sum() / max((s - 1) * (r - 1), 1))
    ms_seed = float(r * ((d.mean(1) - grand) ** 2).sum() / max(s - 1, 1))
    ms_scene = float(s * ((d.mean(0) - grand) ** 2).sum() / max(r - 1, 1))
    return max((ms_seed - ms_rest) / r, 0.0), max((ms_scene - ms_rest) / s, 0.0), ms_rest


def half_width(parts: tuple[float, float, float], seeds: int, scenes: int) -> float:
    """≈ half the report's 95 % interval (seeds, then scenes resampled) of a mean difference over
    seeds × scenes: the residual counted twice, as that bootstrap does."""
    seed, scene, rest = parts
    return 2 * math.sqrt(seed / seeds + scene / scenes + 2 * rest / (seeds * scenes))


def resolvable_at(parts: list[tuple], seeds: int, scenes: int) -> float:
    """The model's smallest resolvable difference at seeds × scenes: the median over rows, as the
    report's own (selfd.report.claims.resolvable)."""
    return statistics.median(half_width(p, seeds, scenes) for p in parts)


def needed(parts: list[tuple], seeds: int, scenes: int, target: float) -> tuple[str, str]:
    """(seeds needed at these scenes, scenes needed at these seeds) to resolve `target`."""
    s_need = next((s for s in range(2, MAX_SEEDS + 1) if resolvable_at(parts, s, scenes) <= target), None)
    floor = resolvable_at([(p[0], 0.0, 0.0) for p in parts], seeds, 1)  # endless scenes leave the seeds' share
    r_need = next((r for r in range(2, 20 * scenes) if resolvable_at(parts, seeds, r) <= target), None) \
        if floor < target else None
    return (str(s_need) if s_need else f"> {MAX_SEEDS}"), (str(r_need) if r_need else "none suffices")


def _row_parts(data: TableData, row, base, target: str, subset: str, metric: str):
    cells = aligned_cells(data, [row, base], target, subset, metric)
    if cells is None:
        return None
    a, b = cells
    keep = (a.frames > 0).all(0)  # scenes every seed has
    return (a.values - b.values)[:, keep]


def power_section(table: str, group: str, data: TableData) -> str:
    """Markdown of one group's power per subset, or "" for a table not sized for a difference."""
    entry = TABLE_CLAIMS.get(table)
    base = table_baseline(table)
    if entry is None or entry.sized_for is None or base is None or data.long is None:
        return ""
    metric, unit, target_diff = entry.metric, entry.unit, entry.sized_for
    rows = sorted((r for r in set(data.stats["row"]) if r != base and not is_control(r)), key=str)
    body = []
    for target in own_targets(data, (base,), "all", metric):
        subsets = sorted(set(data.stats[(data.stats["target"] == target) & (data.stats["metric"] == metric)
                                        & (data.stats["row"] == base)]["subset"]), key=lambda s: (s != "all", s))
        for subset in subsets:
            diffs = [d for r in rows if (d := _row_parts(data, r, base, target, subset, metric)) is not None]
            if not diffs:
                continue
            parts = [components(d) for d in diffs]
            seeds, scenes = diffs[0].shape
            boot, _ = resolvable(data, base, target, subset, metric)
            s_need, r_need = needed(parts, seeds, scenes, target_diff)
            sigmas = (f"{math.sqrt(statistics.median(p)):.1f}" for p in zip(*parts))
            body.append([f"{target} {subset}", f"{seeds} × {scenes}", *sigmas,
                         f"{resolvable_at(parts, seeds, scenes):.1f}", f"{boot:.1f}", s_need, r_need])
    if not body:
        return ""
    head = ["column", "seeds × scenes", "σ seed", "σ scene", "σ rest", "resolvable (model)",
            "resolvable (bootstrap)", f"seeds for ≤ {target_diff:g}", f"scenes for ≤ {target_diff:g}"]
    return md_section(f"Power ({group})",
                      f"What limits the resolution of paired differences against {base} ({unit}; median over the "
                      f"{len(rows)} rows compared): the standard deviations of a row's difference between seeds, "
                      "between scenes (routes) and the rest (an episode's own chance), the smallest resolvable "
                      "difference they imply and the bootstrap's, and the seeds (at these scenes) or scenes (at "
                      f"these seeds) that would resolve {target_diff:g} {unit}.", head, body)


def world_components(per_world: list[list[float]]) -> tuple[float, float]:
    """(σ²_world, σ²_seed) of per-seed values grouped by world: the variance of the world means
    less what their seeds explain, and the pooled within-world variance between seeds."""
    means = [float(np.mean(v)) for v in per_world]
    within = [float(np.var(v, ddof=1)) for v in per_world if len(v) > 1]
    seed = statistics.mean(within) if within else 0.0
    n = statistics.harmonic_mean([len(v) for v in per_world])
    return max(float(np.var(means, ddof=1)) - seed / n, 0.0), seed


def pooled_half(parts: tuple[float, float], worlds: int, seeds: int) -> float:
    """≈ half the pooled interval (intervals.pooled: t(W − 1) × the SE of the mean of world means)
    of a mean over `worlds` draws × `seeds` seeds each."""
    world, seed = parts
    return t975(worlds - 1) * math.sqrt((world + seed / seeds) / worlds)


def _relative(data: TableData, row, base, target: str, subset: str, metric: str) -> list[float]:
    a, b = (seed_runs(data.long, r, target, subset, metric) for r in (row, base))
    return [100 * (a[s][1] / b[s][1] - 1) for s in sorted(set(a) & set(b)) if b[s][1]]


def world_power_section(table: str, group: str, data: TableData) -> str:
    """Markdown of a pooled group's world-level power for the table's headline pair (its relative
    difference per seed, %), or "" without worlds or a headline: how much of its spread is between
    world draws and how much between seeds, and how many worlds would resolve the pooled effect."""
    entry = TABLE_CLAIMS.get(table)
    if not data.worlds or entry is None or entry.headline is None:
        return ""
    (row, base), subset, metric, body = entry.headline, entry.subset, entry.metric, []
    for target in own_targets(data, (row, base), subset, metric):
        per_world = [v for w in data.worlds if len(v := _relative(w, row, base, target, subset, metric)) > 1]
        if len(per_world) < 2:
            continue
        parts, worlds = world_components(per_world), len(per_world)
        seeds = round(statistics.harmonic_mean([len(v) for v in per_world]))
        effect = statistics.mean(float(np.mean(v)) for v in per_world)
        need = next((w for w in range(2, MAX_WORLDS + 1) if pooled_half(parts, w, seeds) < abs(effect)), None)
        body.append([target, f"{worlds} × {seeds}", f"{effect:+.1f}", *(f"{math.sqrt(p):.1f}" for p in parts),
                     f"{pooled_half(parts, worlds, seeds):.1f}", f"{pooled_half(parts, worlds, 2 * seeds):.1f}",
                     str(need) if need else f"> {MAX_WORLDS}"])
    if not body:
        return ""
    head = ["target", "worlds × seeds", f"{row} vs {base} (%)", "σ world (%)", "σ seed (%)", "± now (model)",
            "± at 2× seeds", "worlds to resolve it"]
    return md_section(f"Power over world draws ({group})",
                      f"How the headline difference ({row} against {base}, {METRIC_LABELS.get(metric, metric)} "
                      f"{subset}, relative per seed) spreads between world draws and between seeds, half the pooled "
                      "interval it implies now and at twice the seeds, and the worlds (at these seeds) whose pooled "
                      "interval would exclude 0 at the mean effect (docs/ARCHITECTURE.md \"Power\").", head, body)
