"""The claims at a glance: one table row per claim (its verdict and effect in each group, the
paper's effect, whether it replicates over world draws, what limits it) and reports/claims.png.

An effect is the claim's row's relative gain over the row it is compared with (positive where it
is better), of the comparison that decides the verdict: the weakest one for a claim over several
targets that holds or is unresolved, the most adverse one for a claim that does not hold.
"""
from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from selfd.report.claims import FAILS, HOLDS, NOT_RUN, POOLED, UNRESOLVED, Claim, Effect, Verdict, replicates
from selfd.report.paired import TableData
from selfd.report.paper import paper_cells

LIMIT = 100.0  # the figure's x range, ± (an effect beyond it is cut at the edge)
MAX_NEED = 100.0  # beyond this many times the seeds × scenes, "what limits it" calls the effect near 0
COLOURS = {HOLDS: "tab:green", FAILS: "tab:red", UNRESOLVED: "tab:grey", NOT_RUN: "white"}


def paper_data(spec, paper: dict) -> TableData | None:
    """A table's paper numbers as one exact group (no intervals), or None where it prints none."""
    cells = paper_cells(spec, paper)
    return None if cells.empty else TableData(cells.rename(columns={"value": "mean"}).assign(std=math.nan, n=1))


def key_effect(v: Verdict) -> Effect | None:
    """The effect that decides the verdict (module docstring), or None without one. For a claim
    that needs its effects below a bound (no clear gain) the deciding one is the highest."""
    known = [e for e in v.effects if not math.isnan(e.gain)]
    if not known:
        return None
    sign = -1 if known[0].need.startswith("below") else 1

    def bound(e: Effect, side: str) -> float:
        value = getattr(e, side)
        return sign * (e.gain if math.isnan(value) else value)
    side = ("hi" if sign > 0 else "lo") if v.status == FAILS else ("lo" if sign > 0 else "hi")
    return min(known, key=lambda e: bound(e, side))


def effect_text(e: Effect | None) -> str:
    if e is None:
        return ""
    scale, unit = (100, " %") if e.unit == "%" else (1, " pts")
    bounds = "" if math.isnan(e.lo) or e.lo == e.hi else f" [{scale * e.lo:+.0f}, {scale * e.hi:+.0f}]"
    return f"{scale * e.gain:+.0f}{unit}{bounds}"


def limit(v: Verdict) -> str:
    """One line, in numbers, on what keeps a verdict from holding ("" where it holds)."""
    e = key_effect(v)
    if v.status in (HOLDS, NOT_RUN) or e is None:
        return ""
    if v.gates:
        name, gate = v.gates[0]
        g = key_effect(gate)
        return f"{name} {gate.status}" + (f": {effect_text(g)} on {g.where}, needs {g.need}" if g else "")
    if v.status == FAILS:
        return f"{effect_text(e)} on {e.where}; the claim needs {e.need}"
    half = (e.hi - e.lo) / 2
    if math.isnan(half) or not half:
        return f"no interval on {e.where}"
    need = max((half / abs(e.gain)) ** 2, 1.0) if e.gain else math.inf
    more = (f"about {need:.1f}× the seeds × scenes to resolve it" if need <= MAX_NEED else
            f"an effect near 0 (over {MAX_NEED:g}× the seeds × scenes to resolve it)")
    spread = f"±{100 * half:.0f} points" if e.unit == "%" else f"±{half:.0f} pts"
    return f"{e.where}: {effect_text(e)}, {spread}; {more}"


def _cell(v: Verdict | None) -> str:
    if v is None:
        return "–"
    e = effect_text(key_effect(v))
    return f"**{v.status}**" + (f" {e}" if e else "")


def claims_rows(verdicts: list[tuple[Claim, str, Verdict]], paper: dict[Claim, Verdict],
                labels: dict[str, str], headroom: dict | None = None) -> tuple[pd.DataFrame, list[str]]:
    """The claims table (a row per claim, a column per group) and its group columns. What limits
    a claim is read in its deciding group (the pooled one where it ran, else the first that ran), with the table's
    headroom to its ceilings there (`headroom`: {(table, group): text}) for a paper claim."""
    groups = list(dict.fromkeys(g for _, g, _ in verdicts if g))
    by_claim: dict[Claim, dict[str, Verdict]] = {}
    for claim, group, verdict in verdicts:
        by_claim.setdefault(claim, {})[group] = verdict
    rows = []
    for claim, found in by_claim.items():
        ran = [g for g in groups if g in found and found[g].status != NOT_RUN]  # a group not run limits nothing
        where = next((g for g in reversed(ran) if POOLED in g), None) or next(iter(ran), None) \
            or next((g for g in groups if g in found), None) or next(iter(found))
        why = limit(found[where])
        if why and not claim.control and (room := (headroom or {}).get((claim.table, where))):
            why += f"; {room}"
        text = claim.text + (" *(ours: a control)*" if claim.control else "")
        rows.append([labels.get(claim.table, claim.table), text, *(_cell(found.get(g)) for g in groups),
                     effect_text(key_effect(paper[claim])) if claim in paper else "–",
                     replicates(list(found.items())), why])
    columns = ["table", "claim", *groups, "paper", "replicates", "what limits it"]
    return pd.DataFrame(rows, columns=columns), groups


def _common_prefix(groups: list[str]) -> str:
    """The words every group label starts with ("laptop, synthetic "), cut at a word."""
    if len(groups) < 2:
        return ""
    head = groups[0]
    while not all(g.startswith(head) for g in groups):
        head = head[:-1]
    return head[:head.rfind(" ") + 1] if " " in head else ""


def _scale(e: Effect) -> float:
    return 100.0 if e.unit == "%" else 1.0


def plot_claims(verdicts: list[tuple[Claim, str, Verdict]], paper: dict[Claim, Verdict],
                labels: dict[str, str], path: Path) -> Path | None:
    """claims.png: each claim's deciding effect with its 95 % interval per group (colour: the
    verdict), the paper's as a black diamond; None (and no file) without one effect."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    claims = list(dict.fromkeys(c for c, _, _ in verdicts))
    groups = list(dict.fromkeys(g for _, g, _ in verdicts if g))
    points = [(i, j, v) for i, c in enumerate(claims) for j, g in enumerate(groups)
              for c2, g2, v in verdicts if c2 == c and g2 == g and key_effect(v) is not None]
    if not points:
        return None
    fig, ax = plt.subplots(figsize=(11, 0.42 * len(claims) + 1.8))
    step = 0.7 / max(len(groups), 1)
    for i, j, v in points:
        e, y = key_effect(v), i + (j - (len(groups) - 1) / 2) * step
        lo, hi = (e.lo, e.hi) if not math.isnan(e.lo) else (e.gain, e.gain)
        k = _scale(e)
        ax.plot([k * lo, k * hi], [y, y], color=COLOURS[v.status], lw=2.5 if POOLED in groups[j] else 1.5)
        ax.plot(k * e.gain, y, "o", color=COLOURS[v.status], ms=4, mec="black", mew=0.4)
    for i, c in enumerate(claims):
        if c in paper and (e := key_effect(paper[c])) is not None:
            ax.plot(_scale(e) * e.gain, i, "D", color="black", ms=4)
    ax.set_xlim(max(ax.get_xlim()[0], -LIMIT), min(ax.get_xlim()[1], LIMIT))
    ax.axvline(0, color="black", lw=0.8)
    ax.set_yticks(range(len(claims)))
    ax.set_yticklabels([f"{labels.get(c.table, c.table)}: {c.text[:56]}{'…' if len(c.text) > 56 else ''}"
                        for c in claims], fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("effect: the claim's row's gain over the compared row, 95 % interval\n(relative, %; "
                  "success rates in points); positive = better", fontsize=8)
    common = _common_prefix(groups)
    order = ", ".join(g[len(common):] or g for g in groups)
    ax.set_title(f"Claims at a glance ({common.rstrip(', ') or 'all groups'}). Within a claim, top to bottom: "
                 f"{order}\ngreen holds · red does not hold · grey unresolved · thick: pooled over worlds · "
                 "black diamond: the paper", fontsize=8)
    ax.grid(axis="x", alpha=0.3)
    fig.subplots_adjust(left=0.43, right=0.98, top=1 - 0.75 / fig.get_figheight(), bottom=0.9 / fig.get_figheight())
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
