"""The paper's claims, checked on our runs. A table's claims are one function registered with
`@claims("<table>")` (below; the report reads the registry, TABLE_CLAIMS, in registration
order): a Claim each, worded as the paper states it (the comment above it cites where). A
check reads one (profile, data) group of its table (selfd.report.paired.TableData) and gives a
verdict with effect sizes and 95 % intervals: holds (the interval is on the claimed side), does
not hold (on the other side), unresolved (it straddles), or not run yet. On the paper's own
numbers (exact, no interval) the comparison is of the points.

Image gate: Tables 1 and 2 open with a precondition, that the planner's source-val ADE is at
most GATE_FACTOR × the blind control's (speed and command, no image). Until it holds, the
table's other verdicts are unresolved: a planner that does not use the image cannot show
what web images add. Controls (`control`) are our measurements, not the paper's claims: the
domain shift, and image use (a row beats its grey twin, the same weights shown mid-grey
images, on a target: what its score there owes to the image).
"""
from __future__ import annotations

import math
import statistics
from dataclasses import dataclass, replace
from functools import partial
from typing import Callable

from selfd.report.aggregate import WORLD_SEP, family
from selfd.report.intervals import decide, gain
from selfd.report.layouts import DATASET_LABELS, GREY_PREFIX, METRIC_LABELS, better_sign, column_label
from selfd.report.paired import TableData, compare, describe, name, pooled_data, prefixed_rows, stat, table_data

HOLDS, FAILS, UNRESOLVED, NOT_RUN = "holds", "does not hold", "unresolved", "not run yet"
STATUS = {1: HOLDS, -1: FAILS, 0: UNRESOLVED}
TARGETS = ("nuscenes_singapore", "argoverse", "waymo")  # the paper's targets for an nS-Boston source
SOURCE, BLIND = "nuscenes_boston", "blind"
EXPERT = "expert"  # Table 5's upper bound: the world's expert driving the same routes
CEILINGS = ("oracle_target", "truth_web", EXPERT)  # rows that bound a method (selfd/report/ceilings.py)
GATE_FACTOR = 0.8       # issue 11: the planner must beat the blind control by 20 %
NO_GAIN_MARGIN = 0.05   # ours (the paper gives none): a relative gain below 5 % is "no benefit"
RELIT = ("day", "night")  # a target's relit twins, <target>_<light> (conf/data/synthetic.yaml)
POINT_METRICS = ("sr", "rc")  # percentages already: their effects read in points, not relative
SR_MARGIN = 5.0   # ours (the paper gives none): SR points a row may lose and still be "at least as good"
PAPER_HOURS = (10.0, 100.0)  # Fig. 7's x range (paper_tables.yaml hours_scaling; a test checks they agree)


@dataclass(frozen=True)
class Effect:
    """One comparison behind a verdict: the claim's row's gain over the other (positive where it
    is better on the metric) with its 95 % bounds: a fraction (unit "%"), or in the metric's
    points where the claim's threshold is (success rates), and what the claim needs of it."""
    where: str   # the column, e.g. "nS-Singapore ADE"
    gain: float
    lo: float
    hi: float
    unit: str = "%"
    need: str = "above 0"


@dataclass(frozen=True)
class Verdict:
    status: str
    evidence: str
    reason: str = ""   # why a verdict the numbers would decide is unresolved (the image gate)
    effects: tuple[Effect, ...] = ()  # the comparisons it read (claims.png, the claims table)
    gates: tuple[tuple[str, "Verdict"], ...] = ()  # (gate name, its verdict) where a gate unresolved it


@dataclass(frozen=True)
class Claim:
    table: str
    text: str
    check: Callable[[TableData], Verdict]
    gate: bool = False   # a precondition: the table's other verdicts stand only while it holds
    control: bool = False  # ours, not the paper's: its numbers cannot decide it


@dataclass(frozen=True)
class TableClaims:
    """A table's claims and what its "smallest resolvable difference" line compares: the
    baseline row (a function of the rows: e.g. min, the fewest hours) and the subset its claims
    are about, on `metric` in `unit`."""
    table: str
    claims: tuple[Claim, ...]
    baseline: str | Callable | None = None   # None: no resolution line
    subset: str = "all"
    metric: str = "ade"
    unit: str = "m"
    headline: tuple[str, str] | None = None   # (row, baseline) the strata section compares per stratum
    sized_for: float | None = None   # the difference (in unit) the table is sized to resolve: its power section
    per_source: bool = False   # rows are <source>/<variant>: each source's against its own baseline


TABLE_CLAIMS: dict[str, TableClaims] = {}   # table -> its claims, in registration order


def claims(table: str, baseline: str | Callable | None = None, subset: str = "all", metric: str = "ade",
           unit: str = "m", headline: tuple[str, str] | None = None, sized_for: float | None = None,
           per_source: bool = False):
    """Register a table's claims: decorates fn(claim) -> [Claim, ...], where claim(text, check,
    gate=False) makes a Claim of `table`. A table registers once."""
    def register(fn):
        if table in TABLE_CLAIMS:
            raise ValueError(f"claims of table {table!r} registered twice")
        TABLE_CLAIMS[table] = TableClaims(table, tuple(fn(partial(Claim, table))), baseline, subset, metric, unit,
                                         headline, sized_for, per_source)
        return fn
    return register


def registered_claims(tables=None) -> list[Claim]:
    """Every registered claim (of `tables` only, where given), table by table in registration order."""
    return [c for t, entry in TABLE_CLAIMS.items() if tables is None or t in tables for c in entry.claims]


def _missing(rows, what: str) -> Verdict:
    return Verdict(NOT_RUN, f"missing {what}: {', '.join(map(str, rows))}")


def _combine(verdicts: list[Verdict]) -> Verdict:
    """All hold -> holds; any does not hold -> does not hold; else unresolved."""
    statuses = {v.status for v in verdicts}
    status = FAILS if FAILS in statuses else HOLDS if statuses == {HOLDS} else UNRESOLVED
    return Verdict(status, "; ".join(v.evidence for v in verdicts), effects=sum((v.effects for v in verdicts), ()))


def effect(where: str, g, points: bool = False, need: str = "above 0") -> Effect:
    """An Effect from a gain-oriented interval (selfd.report.intervals.gain): relative, or in
    the metric's own points."""
    return Effect(where, g.diff, g.lo, g.hi, "points", need) if points else Effect(where, g.rel, g.rel_lo, g.rel_hi,
                                                                                  "%", need)


def _gain_verdict(data: TableData, a: tuple, b: tuple, subset: str, metric: str,
                  threshold: float = 0.0, relative: bool = False, subset_b: str | None = None,
                  paired: bool | None = None) -> Verdict | None:
    """Cell a better than cell b (by more than `threshold`, relative: as a fraction of b); b on
    `subset_b` where given; `paired` as selfd.report.paired.compare's."""
    c = compare(data, a, b, subset, metric, subset_b, paired)
    if c is None:
        return None
    g = gain(c.interval, better_sign(metric))
    bounds = (g.rel_lo, g.rel_hi) if relative else (g.lo, g.hi)
    need = f"above {threshold:+.0%}" if relative else "above 0"
    points = not relative and metric in POINT_METRICS
    return Verdict(STATUS[decide(*bounds, threshold)], describe(c), effects=(effect(c.where, g, points, need),))


def table_baseline(table: str) -> str | None:
    """The baseline row a table's registered claims name, where it is one row (not a function)."""
    entry = TABLE_CLAIMS.get(table)
    return entry.baseline if entry and isinstance(entry.baseline, str) else None


def own_targets(data: TableData, rows, subset: str = "all", metric: str = "ade") -> list[str]:
    """The targets every row in `rows` has on `subset`, relit twins left out (their val scenes
    are another target's, relit: selfd.report.claims.night_harder reads them)."""
    twins = {relit(t, light) for t in set(data.stats["target"]) for light in RELIT}
    return [t for t in _targets(data, rows, metric, subset) if t not in twins]


def _targets(data: TableData, rows, metric: str, subset: str) -> list[str]:
    df = data.stats
    picked = df[(df["metric"] == metric) & (df["subset"] == subset)]
    return sorted(set.intersection(*(set(picked[picked["row"] == r]["target"]) for r in rows)))


def better(a, b, metric: str = "ade", target: str = "nuscenes_singapore",
           subset: str = "all") -> Callable[[TableData], Verdict]:
    """Row a is better than row b on one column."""
    def check(data):
        return _gain_verdict(data, (a, target), (b, target), subset, metric) or _missing([a, b], "rows")
    return check


def all_of(*checks: Callable[[TableData], Verdict]) -> Callable[[TableData], Verdict]:
    """Every check holds (see _combine); not run while any part is."""
    def check(data):
        verdicts = [c(data) for c in checks]
        return next((v for v in verdicts if v.status == NOT_RUN), None) or _combine(verdicts)
    return check


def better_on_every_target(a, b, metrics: tuple[str, ...] = ("ade",), subset: str = "all",
                           targets: tuple[str, ...] = ()) -> Callable[[TableData], Verdict]:
    """Row a is better than row b on each metric of each of `targets` (default: every target
    both have) where both have that metric."""
    def check(data):
        parts = [v for m in metrics for t in _targets(data, (a, b), m, subset) if not targets or t in targets
                 if (v := _gain_verdict(data, (a, t), (b, t), subset, m)) is not None]
        return _combine(parts) if parts else _missing([a, b], f"rows (on a common target, {subset})")
    return check


def best_of(row: str, prefix: str, metric: str = "ade", targets: tuple[str, ...] = ("nuscenes_singapore",),
            worst: bool = False) -> Callable[[TableData], Verdict]:
    """Row beats (worst=True: loses to) every other row whose name starts with prefix, on each target."""
    def check(data):
        others = sorted({r for r in data.stats["row"] if str(r).startswith(prefix)} - {row})
        parts = [v for t in targets for o in others
                 if (v := _gain_verdict(data, *(((o, t), (row, t)) if worst else ((row, t), (o, t))),
                                        "all", metric)) is not None]
        return _combine(parts) if parts else _missing([row, f"other {prefix}* rows"], "rows")
    return check


def domain_shift(row: str, source: str, targets: tuple[str, ...], metric: str = "ade",
                 subset: str = "all") -> Callable[[TableData], Verdict]:
    """Row's error on its own source's held-out split is lower than on each target (unpaired scenes)."""
    def check(data):
        parts = [v for t in targets if (v := _gain_verdict(data, (row, source), (row, t), subset, metric))]
        return _combine(parts) if parts else _missing([row], f"evaluations on {source} and the targets")
    return check


def no_clear_gain(a, b, margin: float = NO_GAIN_MARGIN, metric: str = "ade", subset: str = "all",
                  targets: tuple[str, ...] = ()) -> Callable[[TableData], Verdict]:
    """Row a is not better than row b by `margin` (relative) or more on any target: holds when
    every interval of a's relative gain lies below the margin, does not hold when one lies above."""
    flip = {HOLDS: FAILS, FAILS: HOLDS, UNRESOLVED: UNRESOLVED}  # a clear gain refutes the claim

    def check(data):
        below = f"below {margin:+.0%}"
        parts = [replace(v, status=flip[v.status], effects=tuple(replace(e, need=below) for e in v.effects))
                 for t in (targets or _targets(data, (a, b), metric, subset))
                 if (v := _gain_verdict(data, (a, t), (b, t), subset, metric, margin, relative=True))]
        return _combine(parts) if parts else _missing([a, b], "rows (on a common target)")
    return check


def image_gate(row: str, source: str = SOURCE, factor: float = GATE_FACTOR) -> Callable[[TableData], Verdict]:
    """Row's ADE on the source's val split is at most `factor` × the blind control's."""
    def check(data):
        v = _gain_verdict(data, (row, source), (BLIND, source), "all", "ade", 1 - factor, relative=True)
        if v is not None:
            need = f"needs at most {factor:g} × {BLIND}, a Δ of −{1 - factor:.0%}"
            return replace(v, evidence=f"{v.evidence}; {need}")
        return _missing([r for r in (row, BLIND) if r not in set(data.stats["row"])] or [row, BLIND],
                             f"rows on {source}")
    return check


def uses_image(row: str, targets: tuple[str, ...]) -> Callable[[TableData], Verdict]:
    """Row's ADE with each target's images is below its grey twin's (the same weights, every
    image mid-grey): the image, not only speed and command, lowers its error there."""
    return better_on_every_target(row, GREY_PREFIX + row, targets=targets)


def relit(target: str, light: str) -> str:
    """The dataset name of a target's relit twin (all its val scenes at `light`)."""
    return f"{target}_{light}"


def night_harder(row: str, targets: tuple[str, ...], metric: str = "ade") -> Callable[[TableData], Verdict]:
    """Row's day error is below its night error on each target. Where the target has relit twins
    (<target>_day, <target>_night: its val scenes all at day, all at night) they are compared
    scene by scene, so only the light differs; else its day and night subsets, whose disjoint
    scenes also differ in how they drive (unpaired, and confounded by it)."""
    def one(data, t):
        day, night = (relit(t, light) for light in RELIT)
        if {day, night} <= set(_targets(data, (row,), metric, "all")):
            return _gain_verdict(data, (row, day), (row, night), "all", metric, paired=True)
        return _gain_verdict(data, (row, t), (row, t), "day", metric, subset_b="night")

    def check(data):
        parts = [v for t in targets if (v := one(data, t))]
        return _combine(parts) if parts else _missing([row], "day and night evaluations")
    return check


def more_hours_help(metric: str = "ade", low: float = 0.0) -> Callable[[TableData], Verdict]:
    """The most hours of web video beat the fewest of at least `low` hours on every target (rows
    are hours)."""
    def check(data):
        hours = sorted(h for h in set(data.stats["row"]) if h >= low)
        if len(hours) < 2:
            return _missing([f"two or more hours values{f' from {low:g} h' if low else ''}"], "runs")
        return better_on_every_target(hours[-1], hours[0], (metric,))(data)
    return check


def not_worse(a, b, metric: str = "sr", target: str = "town2", margin: float = SR_MARGIN,
              subset: str = "all") -> Callable[[TableData], Verdict]:
    """Row a is at least as good as row b (non-inferiority): holds when the interval of a's gain
    lies above −margin, does not hold when it lies below 0 (a is worse), else unresolved."""
    def check(data):
        c = compare(data, (a, target), (b, target), subset, metric)
        if c is None:
            return _missing([a, b], "rows")
        g = gain(c.interval, better_sign(metric))
        status = UNRESOLVED if math.isnan(g.lo) else HOLDS if g.lo > -margin else FAILS if g.hi < 0 else UNRESOLVED
        return Verdict(status, f"{describe(c)}; needs a Δ above −{margin:g}",
                       effects=(effect(c.where, g, points=True, need=f"above −{margin:g} points"),))
    return check


def judge(claims: list[Claim], data: TableData) -> list[Verdict]:
    """Each claim's verdict on one group of its table, gated by the table's gate claims (the
    paper's numbers have no blind row and are never gated)."""
    verdicts = [c.check(data) for c in claims]
    gates = [(c, v) for c, v in zip(claims, verdicts) if c.gate and v.status != HOLDS]
    if not gates or data.long is None:
        return verdicts
    word = {FAILS: "fails", UNRESOLVED: "unresolved", NOT_RUN: "not run"}
    reason = "; ".join(f"gate \"{c.text.split(':')[0]}\" {word[v.status]}: {v.evidence}" for c, v in gates)
    named = tuple((c.text.split(":")[0], v) for c, v in gates)
    return [v if c.gate or v.status == NOT_RUN else replace(v, status=UNRESOLVED, reason=reason, gates=named)
            for c, v in zip(claims, verdicts)]


POOLED = "pooled"  # the group label's word for a claim read over every world draw of a profile


def table_groups(report, pooled: bool = True) -> list[tuple[str, TableData]]:
    """("profile, data", TableData) of each group of a TableReport, then (pooled) one group per
    profile over its world draws where it has two or more, "laptop, synthetic pooled" (the worlds
    each comparison pools are in its note: "3 worlds: ...")."""
    groups = [(f"{p}, {d}", table_data(report.spec, stats, report.group_runs[(p, d)]))
              for (p, d), stats in report.stats.items()]
    if not pooled:
        return groups
    worlds: dict[str, list] = {}
    for (p, d), (_, data) in zip(report.stats, groups):
        if family(d) != d:
            worlds.setdefault(p, []).append((d.split()[-1], data))
    return groups + [(f"{p}, synthetic {POOLED}", pooled_data([data for _, data in found]))
                     for p, found in worlds.items() if len(found) > 1]


def source_groups(table: str, group: str, data: TableData) -> list[tuple[str, TableData]]:
    """(group, data) as the strata and ceilings sections read it: a per_source table (Tables 4/8)
    once per labelled source, its variants named without the source, the ceilings kept."""
    entry = TABLE_CLAIMS.get(table)
    if entry is None or not entry.per_source:
        return [(group, data)]
    sources = sorted({str(r).split("/")[0] for r in data.stats["row"] if "/" in str(r)})
    return [(f"{group} · source {DATASET_LABELS.get(s, s)}", prefixed_rows(data, s)) for s in sources]


def replicates(results: list[tuple[str, Verdict]]) -> str:
    """Whether a claim replicates over world draws, from its (group, verdict) pairs: "yes" where
    every world decides it the same way (holds, or does not hold), "no" where two worlds decide
    opposite ways, else "not decided"; "" with fewer than two worlds. The pooled verdict is its
    own column: it asks more, that the effect generalise over draws of the world."""
    worlds = [v.status for g, v in results if WORLD_SEP in g]
    if len(worlds) < 2:
        return ""
    if {HOLDS, FAILS} <= set(worlds):
        return "no"
    return "yes" if len(set(worlds)) == 1 and worlds[0] in (HOLDS, FAILS) else "not decided"


def is_control(row) -> bool:
    """A control or a ceiling, not a method: grey images, the blind fit, the ceilings' rows."""
    return str(row).startswith((GREY_PREFIX, BLIND)) or row in CEILINGS


def resolvable(data: TableData, base, target: str, subset: str, metric: str) -> tuple[float, str]:
    """Half the width of the 95 % interval of a paired difference between `base` and another row
    on one column (≈ 2 × its standard error; the median over the rows that are methods, not
    controls or ceilings, as the power section's; NaN: none), and how measured."""
    rows = set(data.stats["row"]) - {base}
    rows = {r for r in rows if not is_control(r)} or rows  # a control's error moves with the baseline's
    found = [c for r in sorted(rows, key=str) if (c := compare(data, (base, target), (r, target), subset, metric))]
    halves = [(c.interval.hi - c.interval.lo) / 2 for c in found if not math.isnan(c.interval.lo)]
    return (statistics.median(halves) if halves else math.nan), (found[0].note if found else "no other row")


def resolution(table: str, data: TableData, subset: str | None = None) -> str | None:
    """The smallest difference a group can resolve on `subset` (default: its claims'), per
    target: `resolvable` between the table's baseline (its registered claims') and another row."""
    entry = TABLE_CLAIMS.get(table)
    if entry is None or entry.baseline is None or data.long is None:
        return None
    rows, base, metric, unit = set(data.stats["row"]), entry.baseline, entry.metric, entry.unit
    subset = subset or entry.subset
    base = base(rows) if callable(base) and rows else base
    parts = []
    for t in own_targets(data, (base,), subset, metric) if base in rows else []:
        half, note = resolvable(data, base, t, subset, metric)
        where = column_label((t, subset, metric))
        if not math.isnan(half):
            mean = stat(data.stats, base, metric, t, subset)[0]
            share = f"{100 * half / mean:.0f} %; " if mean else ""
            parts.append(f"{where} {half:.2f} {unit} ({share}{note})")
        else:
            parts.append(f"{where} unknown ({note})")
    return ("; ".join(parts) + f" (half the 95 % interval of a paired difference between {name(base)} and "
            "another row, ≈ 2 SE; median over the rows that are not controls or ceilings)") if parts else None


ADE = METRIC_LABELS["ade"]


def gate_claim(claim, who: str, row: str) -> Claim:
    """The image gate of a table whose baseline is `row` (issue 11: no verdict without it)."""
    return claim(f"Image gate: {who} ({row}) source-val {ADE} is at most {GATE_FACTOR:g} × the blind "
                 "control's (speed and command, no image)", image_gate(row), gate=True)


@claims("architecture", baseline="bev_command_speed", headline=("bev_command_speed", "cil_baseline"))
def _architecture(claim) -> list[Claim]:
    return [
        gate_claim(claim, "the BEV planner's", "bev_command_speed"),
        # Sec. 4.2: "Our proposed BEV planner with both speed and conditional command input gives the
        # best ADE performance on nS-Singapore" (Table 1; Fig. 8's single branch, 1.21, included).
        claim("The BEV planner with speed and command has the lowest nS-Singapore ADE of the BEV "
              "planners", best_of("bev_command_speed", "bev_")),
        # Sec. 4.2: "Our proposed BEV planner achieves a 1.14 ADE (a nearly 40% reduction in error
        # compared to CIL)" (Table 1: 1.14 vs 1.86).
        claim("The BEV planner (bev_command_speed) beats the CIL baseline on nS-Singapore",
              better("bev_command_speed", "cil_baseline")),
        # Fig. 8 caption: "A multi-branch projection model (c) provides the best results with 1.14 ADE
        # on NS-Singapore in contrast to ... 1.21 ADE for (b)", the single learned branch.
        claim("Multi-branch beats single-branch on nS-Singapore",
              better("bev_command_speed", "bev_single_branch")),
        # Sec. 4.2: "we find the speed measurements to be critical to BEV waypoint prediction"
        # (Table 1: speed only 1.33, command only 4.64).
        claim("Speed is critical: the BEV planner with speed only beats it with command only",
              better("bev_speed", "bev_command")),
    ]


@claims("pseudo_labeling", baseline="bev_planner", headline=("finetuned_whatif_uniform", "bev_planner"))
def _pseudo_labeling(claim) -> list[Claim]:
    return [
        gate_claim(claim, "the baseline's", "bev_planner"),
        # Sec. 4.1: the nS-Boston -> nS-Singapore split "is challenging due to the significant domain
        # shift" (the paper prints no source-val numbers: a precondition of our runs).
        claim("The domain shift is real: the baseline's error on every target exceeds its "
              "error on its own source's held-out split", domain_shift("bev_planner", SOURCE, TARGETS),
              control=True),
        # Ours: what the baseline's target scores owe to the image (Table 2's gains need a planner that sees).
        claim(f"Image use: the baseline's {ADE} on every target is lower with the target's images than "
              "with mid-grey images (the same weights)", uses_image("bev_planner", TARGETS), control=True),
        # Sec. 4.2: "pre-training over the pseudo-labeled YouTube data and fine-tuning on the clean
        # dataset consistently improves ADE, FDE, and collision metrics across evaluation settings".
        claim("Fine-tuned SelfD (what-if uniform) improves ADE, FDE and Coll. over the baseline "
              "on every target", better_on_every_target("finetuned_whatif_uniform", "bev_planner",
                                                        ("ade", "fde", "coll"), targets=TARGETS)),
        # Table 2 caption: "We find uniform sampling to work best"; Sec. 4.2: "our pre-training
        # pipeline [improves] over mixing-based approaches" (FixMatch); Table 2 marks it best.
        # Ours: the what-if labels plan every command from each web frame (Sec. 3.3), so their gain
        # should show where the command bends the plan: the turning stratum (selfd/evaluate/strata.py).
        claim(f"Where what-if acts: fine-tuned SelfD (what-if uniform) lowers the baseline's {ADE} on the "
              "turning frames of every target", better_on_every_target("finetuned_whatif_uniform", "bev_planner",
                                                                      subset="turning", targets=TARGETS),
              control=True),
        claim("Fine-tuned what-if-uniform has the lowest ADE of the fine-tuned rows on every target",
              best_of("finetuned_whatif_uniform", "finetuned_", targets=TARGETS)),
        # Sec. 4.3: self-training without what-if "results in worse performance compared to the
        # baseline BEV planning model, e.g., 1.18 vs. 1.14 ADE and 2.23 vs. 2.16 FDE" (nS-Singapore).
        claim("Self-training without what-if (fine-tuned no_whatif) is worse than the baseline "
              "on nS-Singapore ADE and FDE", better_on_every_target("bev_planner", "finetuned_no_whatif",
                                                                   ("ade", "fde"), targets=("nuscenes_singapore",))),
        # Sec. 4.2: a VO teacher "results in reduced performance" (Table 2: pre-trained VO 4.63,
        # 4.35, 5.16 ADE, the worst pre-trained row on every target).
        claim("Pre-training on VO pseudo-labels gives the worst pre-trained row on every target",
              best_of("pretrained_vo", "pretrained_", targets=TARGETS, worst=True)),
        # Ours: where SelfD's gains come from (Sec. 1: web video of many views teaches the planner to see).
        claim(f"Image use: fine-tuned SelfD's (what-if uniform) {ADE} on every target is lower with the "
              "target's images than with mid-grey images (the same weights)",
              uses_image("finetuned_whatif_uniform", TARGETS), control=True),
    ]


@claims("harsh", baseline="bev_planner", subset="night", headline=("finetuned", "bev_planner"))
def _harsh(claim) -> list[Claim]:
    day = tuple(relit(t, "day") for t in ("nuscenes_singapore", "waymo"))
    return [
        # Ours: night can only take away what the image gives; where the baseline's day score owes
        # nothing to the image, darkness has nothing to remove and the night gate cannot hold.
        claim(f"Image-use gate: the baseline's (bev_planner) relit-day {ADE} on nS-Singapore and Waymo is "
              "lower with the images than with mid-grey images (the same weights)",
              uses_image("bev_planner", day), gate=True, control=True),
        # Table 3 against Table 2: the baseline's night ADE is 1.67 on nS-Singapore (1.14 overall) and
        # 1.81 on Waymo (1.53): night is the harsh condition. A precondition of Table 3's claim.
        claim(f"Night is harder than day: the baseline's (bev_planner) night {ADE} exceeds its day "
              f"{ADE} on nS-Singapore and Waymo", night_harder("bev_planner", ("nuscenes_singapore", "waymo")),
              gate=True),
        # Sec. 4.3: "we find SelfD to efficiently reduce error on nighttime conditions" (Table 3;
        # Argoverse Night left out: "very few samples ... results become less meaningful").
        claim("Fine-tuned SelfD lowers the night ADE and FDE of the baseline on nS-Singapore and Waymo",
              better_on_every_target("finetuned", "bev_planner", ("ade", "fde"), "night",
                                     ("nuscenes_singapore", "waymo"))),
    ]


@claims("iterations", baseline="bev_planner", headline=("iter1_finetuned", "bev_planner"))
def _iterations(claim) -> list[Claim]:
    return [
        # Appendix, Additional Iterations: "we do not find benefits from such additional iterations
        # ... no further gains are observed after an additional fine-tuning" (Table 6).
        claim(f"A second iteration brings no benefit: iter2 fine-tuned is not {NO_GAIN_MARGIN:.0%} or "
              "more better than iter1 fine-tuned on any target",
              no_clear_gain("iter2_finetuned", "iter1_finetuned", targets=TARGETS)),
    ]


@claims("initial_dataset", baseline="bev_planner", headline=("finetuned", "bev_planner"), per_source=True)
def _initial_dataset(claim) -> list[Claim]:
    return [
        # Sec. 4.4, Impact of Initial Training Data (Table 4: Argoverse or Waymo instead of nS-Boston,
        # tested on nS-Singapore): "overall we find similar trends in performance regardless of the
        # original training dataset": SelfD fine-tuned beats that source's baseline.
        claim("Similar trends from every initial dataset: with Argoverse or Waymo as the labelled source, "
              "fine-tuned SelfD beats that source's baseline on nS-Singapore ADE",
              all_of(*(better(f"{s}/finetuned", f"{s}/bev_planner") for s in ("argoverse", "waymo")))),
    ]


@claims("hours", baseline=min)
def _hours(claim) -> list[Claim]:
    return [
        # Sec. 4.5 (Fig. 7, a plot without printed numbers): the results "suggest further gains can
        # be made with larger and more diverse pre-training datasets from the web".
        # Judged, as the paper's figure reads, from its lowest hours (10 h) up; over all the hours
        # run (from 1 h: ours) as a control.
        claim(f"More pseudo-labeled web video lowers the {ADE} over the paper's range: the highest hours run "
              f"beat {PAPER_HOURS[0]:g} h on every target", more_hours_help(low=PAPER_HOURS[0])),
        claim(f"More pseudo-labeled web video lowers the {ADE}: the most hours beat the fewest on every target",
              more_hours_help(), control=True),
    ]


@claims("capacity", baseline="narrow_high")
def _capacity(claim) -> list[Claim]:
    return [
        # Ours, beyond the paper: Sec. 4.5 (beside Fig. 7) says more web video "requires further study
        # in the future, e.g., with respect to larger network capacity". Both are controls: the paper
        # states no result to reproduce.
        claim(f"A wider planner lowers the {ADE} at the most hours of web video: wide_high beats narrow_high "
              "on every target", better_on_every_target("wide_high", "narrow_high"), control=True),
        claim(f"A wider planner lowers the {ADE} at the fewest hours of web video: wide_low beats narrow_low "
              "on every target", better_on_every_target("wide_low", "narrow_low"), control=True),
    ]


@claims("closed_loop", baseline="bev_planner", metric="sr", unit="points", sized_for=6.0)  # issue 30: per weather
def _closed_loop(claim) -> list[Claim]:
    return [
        # Table 5 (closed loop, CARLA; ours: the embedded world's Town 1 -> Town 2, NoCrash-style).
        # Sec. 4.2, "Closed-Loop Evaluation in CARLA": "When training SelfD using pseudo-labeled data
        # from Town 01, we achieve a near doubling in the success rate, from 12% to 25%" (Table 5).
        claim("SelfD (Town 1) drives better than the BEV planner: a higher Town 2 success rate",
              better("selfd_town1", "bev_planner", "sr", "town2")),
        # Sec. 4.2, ibid.: "We further pseudo-label and use in pre-training an unlabeled dataset from Town 2
        # (i.e., SelfD - Town 1 & 2), showing additional gains in driving performance across metrics"
        # (Table 5: SR 26 vs 25, RC 74.50 vs 71.84, Coll. 5.18 vs 11.51).
        claim(f"SelfD (Town 1 + 2) is at least as good as SelfD (Town 1): its Town 2 success rate is "
              f"not lower by more than {SR_MARGIN:g} points", not_worse("selfd_town1_2", "selfd_town1")),
        # Sec. 4.2, ibid.: "while our CIL Baseline benefits from the known fixed perspective transform
        # assumption the BEV planner has no knowledge of camera parameters and must learn it from the
        # data" (Table 5: CIL SR 16 vs BEV Planner 12; RC 66.88 vs 65.66). In CARLA's fixed camera the
        # BEV planner does not beat CIL (it does on nS-Singapore, Table 1: that claim is architecture's).
        claim(f"With the suite's fixed camera the CIL baseline, given the projection, is at least as "
              f"good as the BEV planner, which learns it: its Town 2 success rate is not lower by more than "
              f"{SR_MARGIN:g} points", not_worse("cil_baseline", "bev_planner")),
    ]


CLAIMS = registered_claims()  # the claims registered above (other modules may register more)
