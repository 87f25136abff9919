"""Learning curve of the image gate (issue 11): the baseline's source-val ADE against samples
seen, beside the blind control (per-command regression on speed, no image) fit on the same
train split. The default profile is sized from this curve: the smallest training whose ADE is
<= GATE x the blind row's, with margin.

    python -m benchmarks.learning_curve                       # the default points below
    python -m benchmarks.learning_curve points=0.05x8,0.1x16 seed=1 runtime.threads=2
    python -m benchmarks.learning_curve profile=smoke points=1x1 out=/tmp/lc   # a quick look

A point `SxE` trains on the source's train split at profile.scale=S for E epochs. Everything
runs through the sweep's stages and cache, so a killed run, rerun, recomputes nothing that
finished; each finished point is merged into reports/learning_curve.json (keyed by its
settings) and the figure reports/learning_curve.png is redrawn from that file.
"""
from __future__ import annotations

import json
import statistics
from pathlib import Path

from tqdm import tqdm

from selfd.cli.base import run
from selfd.core.io import atomic_write
from selfd.errors import SelfdError
from selfd.stages import METRICS, Cache
from selfd.stages.prepare import open_store
from selfd.sweep.build import supervised
from selfd.sweep.config import compose_config
from selfd.sweep.recipes import blind
from selfd.sweep.run import Settings
from selfd.sweep.single import compute

GATE = 0.8  # the image gate: baseline ADE <= GATE x blind ADE on the source's val split
OUT = Path(__file__).resolve().parent.parent / "reports" / "learning_curve"
DEFAULT_POINTS = "0.05x4,0.05x8,0.05x16,0.1x16"


def parse_points(text: str) -> list[tuple[float, int]]:
    try:
        return [(float(s), int(e)) for s, e in (p.lower().split("x") for p in text.split(","))]
    except ValueError:
        raise SelfdError(f"points={text}: expected scale x epochs pairs like 0.05x8,0.1x16") from None


def _ade(cache: Cache, plan, target: str) -> float:
    return json.loads((cache.path(plan.metrics[target].ref) / METRICS).read_text())["all"]["ade"]


def measure(scale: float, epochs: int, overrides: list[str]) -> dict:
    """Train the baseline and fit the blind row at one point; their source-val ADE."""
    cfg = compose_config([f"profile.scale={scale}", f"profile.epochs={epochs}", *overrides])
    cfg["targets"] = [cfg["source"]]  # the source's own val split: never a target
    settings = Settings.from_config(cfg)
    plans = {"bev_planner": supervised(cfg, "bev_planner"), "blind": blind(cfg, "blind")}
    cache = compute([n for p in plans.values() for n in p.nodes.values()], settings)
    train = plans["bev_planner"].nodes["train"]
    frames = len(open_store(cache.path(plans["bev_planner"].nodes[f"prepare.{cfg['source']}.train"].ref)))
    return {"scale": scale, "epochs": epochs, "seed": cfg["seed"], "profile": cfg["profile"]["name"],
            "image_size": list(cfg["profile"]["image_size"]), "backbone": cfg["profile"]["backbone"],
            "lr_schedule": cfg["train"]["lr_schedule"],
            "rig_jitter": [cfg["train"]["augment"].get(k, 0.0) for k in ("zoom", "shift")],
            "train_frames": frames, "train_wall_s": cache.manifest(train.ref).get("wall_s"),
            "ade": _ade(cache, plans["bev_planner"], cfg["source"]),
            "blind_ade": _ade(cache, plans["blind"], cfg["source"])}


def _setting(p: dict) -> str:
    """The model and recipe a point was measured with (one line of the figure)."""
    zoom, shift = p.get("rig_jitter", (0.0, 0.0))  # points measured before it existed had none
    jitter = f", rig jitter {zoom:g}/{shift:g}" if zoom or shift else ""
    return (f"{p['backbone']} {p['image_size'][0]}x{p['image_size'][1]} "
            f"{p.get('lr_schedule', 'constant')} lr{jitter}")


def _key(p: dict) -> str:
    return f"{p['profile']} {_setting(p)} s{p['scale']} e{p['epochs']} seed{p['seed']}"


def merge(path: Path, points: list[dict]) -> list[dict]:
    old = json.loads(path.read_text()) if path.is_file() else []
    merged = {_key(p): p for p in old + points}
    rows = sorted(merged.values(), key=_key)
    with atomic_write(path) as f:
        json.dump(rows, f, indent=1)
    return rows


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib
    import matplotlib.ticker
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.2, 5.0))
    for i, label in enumerate(sorted({_setting(p) for p in rows})):
        pts = [p for p in rows if _setting(p) == label]
        colour = f"C{i}"
        for frames in sorted({p["train_frames"] for p in pts}):  # a line per train split: epochs vary
            line = sorted((p for p in pts if p["train_frames"] == frames), key=lambda p: p["epochs"])
            ax.plot([frames * p["epochs"] for p in line], [p["ade"] for p in line], "o-", color=colour,
                    label=f"BEV planner, {label}" if frames == min(p["train_frames"] for p in pts) else None)
        for p in pts:
            ax.annotate(f"{p['train_frames']}x{p['epochs']}", (p["train_frames"] * p["epochs"], p["ade"]),
                        textcoords="offset points", xytext=(5, 3 - 9 * i), fontsize=6, color=colour)
    seen = sorted({p["train_frames"] * p["epochs"] for p in rows})
    blind = [statistics.mean(p["blind_ade"] for p in rows if p["train_frames"] * p["epochs"] == s) for s in seen]
    ax.plot(seen, blind, "kx", label="blind (speed + command, no image)")
    ax.plot(seen, [GATE * b for b in blind], "k--", lw=1, label=f"image gate: {GATE} x blind")
    ax.set_xscale("log")
    ticks = sorted({p["train_frames"] * p["epochs"] for p in rows})
    ax.set_xticks(ticks, [f"{t / 1000:.1f}K" for t in ticks])
    ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())  # only the measured points
    ax.set_xlabel("training samples seen (train frames x epochs)")
    ax.set_ylabel("ADE on the source's val split (m)")
    ax.margins(x=0.1, y=0.1)  # room for the points' labels
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2)  # below: no point hidden
    ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_write(path, "wb") as f:
        fig.savefig(f, format="png", dpi=130)
    plt.close(fig)


def main(argv: list[str]) -> None:
    own = {k: v for k, _, v in (a.partition("=") for a in argv) if k in ("points", "out")}
    text, out = own.get("points", DEFAULT_POINTS), Path(own.get("out", OUT))
    overrides = [a for a in argv if a.partition("=")[0] not in own]
    done = []
    for scale, epochs in tqdm(parse_points(text), desc="learning curve", unit="point"):
        point = measure(scale, epochs, overrides)
        done.append(point)
        tqdm.write(f"{_key(point)}: ADE {point['ade']:.3f}, blind {point['blind_ade']:.3f}, "
                   f"ratio {point['ade'] / point['blind_ade']:.2f} (gate {GATE})")
        plot(merge(out.with_suffix(".json"), [point]), out.with_suffix(".png"))


if __name__ == "__main__":
    run(main)  # selfd.cli.base: a SelfdError is one `error:` line (exit 2), Ctrl-C one line
