"""The paper's claims, checked on our runs. One Claim per entry in CLAIMS; checks are built
from a few small factories and read the per-table stats (row, target, subset, metric, mean,
std, n) of one profile and data family.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import pandas as pd

from selfd.report.layouts import DATASET_LABELS, METRIC_LABELS, better_sign, column_label

HOLDS, FAILS, NOT_RUN = "holds", "does not hold", "not run yet"
TARGETS = ("nuscenes_singapore", "argoverse", "waymo")  # the paper's targets for an nS-Boston source


@dataclass(frozen=True)
class Verdict:
    status: str      # HOLDS | FAILS | NOT_RUN
    evidence: str


@dataclass(frozen=True)
class Claim:
    table: str
    text: str
    check: Callable[[pd.DataFrame], Verdict]


def _stat(df: pd.DataFrame, row, metric: str, target: str, subset: str = "all"):
    hit = df[(df["row"] == row) & (df["target"] == target) & (df["subset"] == subset)
             & (df["metric"] == metric)]
    return None if hit.empty else tuple(hit.iloc[0][["mean", "std", "n"]])


def _has_std(stat) -> bool:
    return stat[2] > 1 and not math.isnan(stat[1])


def _show(name, stat) -> str:
    return f"{name} {stat[0]:.2f}" + (f" ± {stat[1]:.2f}" if _has_std(stat) else "")


def _noise(a, b) -> str:
    """Say so when two means are closer than the seeds' spread."""
    spread = max((s[1] for s in (a, b) if _has_std(s)), default=None)
    return " (within one std over seeds)" if spread is not None and abs(a[0] - b[0]) <= spread else ""


def _missing(rows, what: str) -> Verdict:
    return Verdict(NOT_RUN, f"missing {what}: {', '.join(map(str, rows))}")


def better(a: str, b: str, metric: str = "ade", target: str = "nuscenes_singapore",
           subset: str = "all") -> Callable[[pd.DataFrame], Verdict]:
    """Row a is better than row b on one column."""
    def check(df):
        sa, sb = _stat(df, a, metric, target, subset), _stat(df, b, metric, target, subset)
        if sa is None or sb is None:
            return _missing([r for r, s in ((a, sa), (b, sb)) if s is None], "rows")
        holds = better_sign(metric) * (sa[0] - sb[0]) > 0
        where = column_label((target, subset, metric))
        evidence = f"{where}: {_show(a, sa)} vs {_show(b, sb)}{_noise(sa, sb)}"
        return Verdict(HOLDS if holds else FAILS, evidence)
    return check


def best_of(row: str, prefix: str, metric: str = "ade", target: str = "nuscenes_singapore",
            subset: str = "all", worst: bool = False) -> Callable[[pd.DataFrame], Verdict]:
    """Row is the best (worst=True: the worst) of the rows whose name starts with prefix."""
    def check(df):
        rows = sorted({r for r in df["row"] if str(r).startswith(prefix)})
        stats = {r: s for r in rows if (s := _stat(df, r, metric, target, subset)) is not None}
        if row not in stats or len(stats) < 2:
            return _missing([row] if row not in stats else [f"other {prefix}* rows"], "rows")
        sign = better_sign(metric) * (-1 if worst else 1)
        holds = all(sign * (stats[row][0] - s[0]) > 0 for r, s in stats.items() if r != row)
        ranked = sorted(stats.items(), key=lambda kv: -sign * kv[1][0])
        shown = "; ".join(_show(r, s) for r, s in ranked)
        return Verdict(HOLDS if holds else FAILS, f"{column_label((target, subset, metric))}: {shown}")
    return check


def better_on_every_target(a: str, b: str, metric: str = "ade", subset: str = "all",
                           targets: tuple[str, ...] = ()) -> Callable[[pd.DataFrame], Verdict]:
    """Row a is better than row b on each of `targets` (default: every target both have)."""
    def check(df):
        names = sorted(set(targets) & set(_targets(df, (a, b), metric, subset)) if targets
                       else _targets(df, (a, b), metric, subset))
        if not names:
            return _missing([a, b], "rows (on a common target)")
        verdicts = [better(a, b, metric, t, subset)(df) for t in names]
        holds = all(v.status == HOLDS for v in verdicts)
        return Verdict(HOLDS if holds else FAILS, "; ".join(v.evidence for v in verdicts))
    return check


def domain_shift(row: str, source: str, targets: tuple[str, ...], metric: str = "ade",
                 subset: str = "all") -> Callable[[pd.DataFrame], Verdict]:
    """Row's error on each target exceeds its error on its own source's held-out split."""
    def check(df):
        home = _stat(df, row, metric, source, subset)
        away = {t: s for t in targets if (s := _stat(df, row, metric, t, subset)) is not None}
        if home is None or not away:
            return _missing([row], f"evaluations on {source} and the targets")
        sign = better_sign(metric)
        holds = all(sign * (home[0] - s[0]) > 0 for s in away.values())
        shown = "; ".join(_show(column_label((t, subset, metric)), s) for t, s in away.items())
        return Verdict(HOLDS if holds else FAILS,
                       f"{row}: {_show(column_label((source, subset, metric)), home)} (own source) vs {shown}")
    return check


def _targets(df: pd.DataFrame, rows, metric: str, subset: str) -> list[str]:
    picked = df[(df["metric"] == metric) & (df["subset"] == subset)]
    common = set.intersection(*(set(picked[picked["row"] == r]["target"]) for r in rows))
    return sorted(common)


def no_clear_gain(a: str, b: str, metric: str = "ade", subset: str = "all",
                  targets: tuple[str, ...] = ()) -> Callable[[pd.DataFrame], Verdict]:
    """Row a is not clearly better than row b: on no target better by more than the seeds' std
    (with one seed, by more than 2 %)."""
    def check(df):
        names = list(targets) or _targets(df, (a, b), metric, subset)
        stats = {t: (_stat(df, a, metric, t, subset), _stat(df, b, metric, t, subset)) for t in names}
        stats = {t: v for t, v in stats.items() if None not in v}
        if not stats:
            return _missing([a, b], "rows (on a common target)")
        clear = []
        for sa, sb in stats.values():
            gain = better_sign(metric) * (sa[0] - sb[0])
            margin = max((s[1] for s in (sa, sb) if _has_std(s)), default=0.02 * abs(sb[0]))
            clear.append(gain > margin)
        evidence = "; ".join(f"{column_label((t, subset, metric))}: {_show(a, sa)} vs {_show(b, sb)}"
                             for t, (sa, sb) in stats.items())
        return Verdict(FAILS if any(clear) else HOLDS, evidence)
    return check


def largest_gain_at(a: str, b: str, subset: str, metric: str = "ade") -> Callable[[pd.DataFrame], Verdict]:
    """Row a's relative gain over row b is larger on `subset` than on all samples, on every
    target that has the subset."""
    def check(df):
        names = _targets(df, (a, b), metric, subset)
        parts, holds = [], True
        for t in names:
            cut = [_stat(df, r, metric, t, s) for s in (subset, "all") for r in (a, b)]
            if None in cut:
                continue
            gains = [better_sign(metric) * (x[0] - y[0]) / abs(y[0]) for x, y in ((cut[0], cut[1]), (cut[2], cut[3]))]
            holds &= gains[0] > gains[1]
            parts.append(f"{DATASET_LABELS.get(t, t)}: gain {100 * gains[0]:+.0f} % {subset} vs "
                         f"{100 * gains[1]:+.0f} % all")
        if not parts:
            return _missing([a, b], f"rows with a {subset} subset")
        return Verdict(HOLDS if holds else FAILS, "; ".join(parts))
    return check


def falls_with_hours(metric: str = "ade", subset: str = "all") -> Callable[[pd.DataFrame], Verdict]:
    """On every target, the error falls at each step up in hours (rows are hours)."""
    def check(df):
        picked = df[(df["metric"] == metric) & (df["subset"] == subset)]
        curves = {t: g.sort_values("row") for t, g in picked.groupby("target") if len(g) >= 2}
        if not curves:
            return _missing(["two or more hours values"], "runs")
        parts, holds = [], True
        for target, curve in curves.items():
            holds &= bool((curve["mean"].diff().dropna() < 0).all())
            steps = " → ".join(_show(f"{h:g} h", (m, s, n)) for h, m, s, n in
                               curve[["row", "mean", "std", "n"]].itertuples(index=False))
            parts.append(f"{column_label((target, subset, metric))}: {steps}")
        return Verdict(HOLDS if holds else FAILS, "; ".join(parts))
    return check


CLAIMS = [
    Claim("architecture", "Speed + command has the lowest ADE of the BEV rows",
          best_of("bev_command_speed", "bev_")),
    Claim("architecture", "The learned BEV planner (bev_command_speed) beats the CIL baseline",
          better("bev_command_speed", "cil_baseline")),
    Claim("architecture", "Multi-branch beats single-branch",
          better("bev_command_speed", "bev_single_branch")),
    Claim("architecture", "Dropping speed (bev_command) hurts more than dropping command (bev_speed)",
          better("bev_speed", "bev_command")),
    Claim("pseudo_labeling", "The domain shift is real: the baseline's error on every target exceeds its "
          "error on its own source's held-out split", domain_shift("bev_planner", "nuscenes_boston", TARGETS)),
    Claim("pseudo_labeling", "Fine-tuned what-if-uniform beats the baseline on every target",
          better_on_every_target("finetuned_whatif_uniform", "bev_planner", targets=TARGETS)),
    Claim("pseudo_labeling", "Self-training without what-if (fine-tuned no_whatif) gives no clear gain "
          "over the baseline", no_clear_gain("finetuned_no_whatif", "bev_planner",
                                             targets=TARGETS)),
    Claim("pseudo_labeling", "VO pre-training is the worst pre-trained row",
          best_of("pretrained_vo", "pretrained_", worst=True)),
    Claim("harsh", "SelfD's (fine-tuned) gain over the baseline is largest at night",
          largest_gain_at("finetuned", "bev_planner", "night")),
    Claim("iterations", "A second iteration adds nothing (iter2 fine-tuned not clearly better than iter1)",
          no_clear_gain("iter2_finetuned", "iter1_finetuned")),
    Claim("hours", f"{METRIC_LABELS['ade']} falls with hours of pseudo-labeled video", falls_with_hours()),
]
