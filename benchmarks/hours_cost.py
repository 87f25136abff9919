"""What each hours point of Fig. 7 costs: per stage of the web pipeline (render the web video,
pseudo-label it, pre-train on it, fine-tune, evaluate), its wall time and its process's peak
resident memory, from the manifests of the cache entries a sweep of `+table=hours` computed.

    python -m benchmarks.hours_cost seed=0 [cache_dir=...] [other overrides]
    python -m benchmarks.hours_cost seed=0 --record      # ... into reports/performance.md

Wall per web hour should stay flat as the hours grow (each stage linear in the web frames) and
the peak memory should not grow with them (no stage holds the whole web set): the last columns
give both against the lowest hours point. Entries computed before manifests recorded memory
show "–". Stages computed while other work shared the CPU read slower (the load is not known
here; run the sweep alone for wall-time figures).
"""
from __future__ import annotations

from pathlib import Path

from benchmarks.table_times import OUT
from selfd.cli.base import run
from selfd.errors import SelfdError
from selfd.stages import Cache
from selfd.sweep.cells import expand
from selfd.sweep.config import Composer

STEPS = {"render": "prepare.web.train", "label": "label.1", "pre-train": "pretrain.1", "fine-tune": "finetune.1"}
SECTION = "## Cost per hours point (Fig. 7; benchmarks/hours_cost.py)"


def _cost(cache: Cache, nodes: list) -> tuple[float, float | None]:
    """Summed wall seconds and the highest peak MiB (None: not recorded) of complete entries."""
    manifests = [cache.manifest(n.ref) for n in nodes]
    peaks = [m["peak_rss_mb"] for m in manifests if m.get("peak_rss_mb") is not None]
    return sum(m["wall_s"] for m in manifests), (max(peaks) if len(peaks) == len(manifests) else None)


def hours_costs(overrides: list[str]) -> list[dict]:
    """One dict per hours point: hours, web frames, and (wall s, peak MiB) per step."""
    compose = Composer()
    rest = overrides + ([] if any(o.startswith("seeds=") for o in overrides) else ["seeds=1"])
    top = compose(["+table=hours", *rest])
    cache = Cache(Path(top["cache_dir"]))
    points = []
    for cell in expand(["+table=hours", *rest], compose):
        nodes = cell.plan.nodes
        if missing := [n.label for n in nodes.values() if not cache.complete(n.ref)]:
            raise SelfdError(f"{cell.run_name}: {len(missing)} stage(s) not in {cache.root} (e.g. {missing[0]}): "
                             "sweep +table=hours with these overrides first")
        web = cache.manifest(nodes[STEPS["render"]].ref)
        point = {"hours": float(cell.config["profile"]["web_hours"]), "frames": _frames(cache, nodes[STEPS["render"]]),
                 "cpu": web.get("cpu", "?")}
        point |= {step: _cost(cache, [nodes[role]]) for step, role in STEPS.items()}
        point["evaluate"] = _cost(cache, [n for role, n in nodes.items() if role.startswith("evaluate.")])
        points.append(point)
    return sorted(points, key=lambda p: p["hours"])


def _frames(cache: Cache, node) -> int:
    from selfd.stages.prepare import open_store  # the store's own count of its frames
    return len(open_store(cache.path(node.ref)))


WEB = ("render", "label", "pre-train")  # the steps that read the web video


def _web(point: dict) -> tuple[float, float | None]:
    """The web pipeline's wall seconds per hour and its highest peak MiB (None: not recorded)."""
    peaks = [point[s][1] for s in WEB if point[s][1] is not None]
    return sum(point[s][0] for s in WEB) / point["hours"], (max(peaks) if peaks else None)


def table(points: list[dict]) -> str:
    steps = [*STEPS, "evaluate"]
    low_web, low_peak = _web(points[0])
    head = ("| hours | web frames | " + " | ".join(f"{s} s / MiB" for s in steps)
            + " | web pipeline s per hour | its peak MiB | per hour vs lowest | peak vs lowest |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for p in points:
        web, peak = _web(p)
        cells = " | ".join(f"{p[s][0]:.0f} / {'–' if p[s][1] is None else f'{p[s][1]:.0f}'}" for s in steps)
        ratio = f"{peak / low_peak:.2f}x" if peak and low_peak else "–"
        lines.append(f"| {p['hours']:g} | {p['frames']} | {cells} | {web:.0f} | "
                     f"{'–' if peak is None else f'{peak:.0f}'} | {web / low_web:.2f}x | {ratio} |")
    return "\n".join(lines) + "\n"


def record(text: str, path: Path = OUT) -> None:
    """Replace performance.md's SECTION (kept last) with `text`."""
    old = path.read_text() if path.is_file() else ""
    head, _, rest = old.partition(SECTION)
    after = rest[rest.find("\n## "):] if "\n## " in rest else ""
    path.write_text(head.rstrip("\n") + f"\n\n{SECTION}\n\n{text}" + after)


def main(argv: list[str]) -> None:
    keep, argv = "--record" in argv, [a for a in argv if a != "--record"]
    points = hours_costs(argv)
    text = (f"`python -m benchmarks.hours_cost {' '.join(argv)}` ({points[0]['cpu']}; wall of each stage as "
            "the sweep computed it, its process's peak resident memory; web pipeline = render + label + "
            "pre-train):\n\n" + table(points))
    print(text)
    if keep:
        record(text)


if __name__ == "__main__":
    run(main)
