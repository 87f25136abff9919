"""Closed-loop learning curve (issue 13): the BEV planner's Town 2 success rate against labelled
Town 1 frames, with and without recovery data, at reduced scale. The laptop profile's
closed_loop sizes are chosen from it: the fewest frames x epochs whose SR is clearly above 0.

    nice -n 19 python -m benchmarks.closed_loop_curve                          # the points below
    nice -n 19 python -m benchmarks.closed_loop_curve points=800x8@0.5 routes=6 runtime.threads=2

A point `FxE@R` trains the planner on F labelled Town 1 frames (a share R of their scenes
recovery data) for E epochs and drives it on Town 2's first `routes` routes in `weathers`
(default: the train weather day_clear). Everything runs through the sweep's stages and cache
(the table's own nodes: a laptop table with the same sizes reuses them), so a killed run,
rerun, recomputes nothing that finished. Each point is merged into
reports/closed_loop_curve.json (keyed by its settings) with its wall times and the load
average, since the development machine's cores are shared.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

from tqdm import tqdm

from selfd.cli.base import run
from selfd.core.io import atomic_write
from selfd.errors import SelfdError
from selfd.evaluate.controller import ControllerConfig
from selfd.stages import METRICS
from selfd.sweep.closed_loop_cells import drive_node, suite_node, suite_train_cfg
from selfd.sweep.build import train_node
from selfd.sweep.config import compose_config
from selfd.sweep.run import Settings
from selfd.sweep.single import compute

OUT = Path(__file__).resolve().parent.parent / "reports" / "closed_loop_curve.json"
DEFAULT_POINTS = "800x8@0,800x8@0.5,1600x4@0.5,3200x2@0.5,3200x4@0.5"
OWN = ("points", "routes", "weathers", "out")


def parse_points(text: str) -> list[tuple[int, int, float]]:
    try:
        return [(int(f), int(e), float(r)) for f, e, r in
                (p.lower().replace("@", "x").split("x") for p in text.split(","))]
    except ValueError:
        raise SelfdError(f"points={text}: expected frames x epochs @ recovery, like 800x8@0.5") from None


def measure(frames: int, epochs: int, recovery: float, routes: int, weathers: str, overrides: list[str]) -> dict:
    """Train the BEV planner at one point and drive it; its closed-loop metrics and costs."""
    cfg = compose_config([f"profile.closed_loop.samples.train={frames}", f"profile.closed_loop.epochs={epochs}",
                          f"profile.closed_loop.recovery={recovery}", f"profile.closed_loop.routes={routes}",
                          f"profile.closed_loop.weathers={weathers}", "profile.closed_loop.record=0", *overrides])
    cl, load = cfg["closed_loop"], os.getloadavg()[0]
    source = suite_node(cfg, [cl["train_town"]], "train", labelled=True)
    model = train_node(suite_train_cfg(cfg), source, f"train bev_planner {frames}x{epochs}@{recovery}")
    drive = drive_node(cfg, model, list(cl["weathers"]), f"bev_planner {frames}x{epochs}@{recovery}")
    cache = compute([source, model, drive], Settings.from_config(cfg))
    metrics = json.loads((cache.path(drive.ref) / METRICS).read_text())
    wall = {role: cache.manifest(n.ref).get("wall_s") for role, n in (("render", source), ("train", model),
                                                                       ("drive", drive))}
    return {"frames": frames, "epochs": epochs, "recovery": recovery, "routes": routes, "weathers": cl["weathers"],
            "profile": cfg["profile"]["name"], "seed": cfg["seed"], "image_size": list(cfg["profile"]["image_size"]),
            "backbone": cfg["profile"]["backbone"], "episode": cl["episode"], "labels": cl["labels"],
            "points_loss": cl["points_loss"], "steer_kp": ControllerConfig().steer_pid.kp,
            "metrics": metrics, "wall_s": wall, "load_average": [load, os.getloadavg()[0]],
            "cores": os.cpu_count()}


def _key(p: dict) -> str:
    """A point's settings; labels, point loss and steering gain as issue 13 changed them (a
    point recorded before says nothing of them: driven labels, no point loss, kp 1.0)."""
    return (f"{p['profile']} {p['backbone']} {p['image_size'][0]}x{p['image_size'][1]} {p['frames']}x{p['epochs']}"
            f"@{p['recovery']} routes{p['routes']} {'+'.join(p['weathers'])} seed{p['seed']} "
            f"labels={p.get('labels', 'driven')} points_loss={p.get('points_loss')} kp={p.get('steer_kp', 1.0)}")


def merge(path: Path, points: list[dict]) -> list[dict]:
    old = json.loads(path.read_text()) if path.is_file() else []
    rows = sorted({_key(p): p for p in old + points}.values(), key=_key)
    with atomic_write(path) as f:
        json.dump(rows, f, indent=1)
    return rows


def line(p: dict) -> str:
    m, w = p["metrics"]["all"], p["wall_s"]
    causes = ", ".join(f"{k} {m[k]}" for k in ("collision", "off_route", "timeout", "stuck") if m.get(k))
    return (f"{_key(p)}: SR {m['sr']:.0f} % ({m['success']}/{m['episodes']}), RC {m['rc']:.0f} %, "
            f"coll/10km {m['coll_per_10km']:.0f}; failures: {causes or 'none'}; wall s render "
            f"{w['render']}, train {w['train']}, drive {w['drive']} (load {p['load_average'][0]:.1f}"
            f"-{p['load_average'][1]:.1f} on {p['cores']} cores)")


def main(argv: list[str]) -> None:
    own = {k: v for k, _, v in (a.partition("=") for a in argv) if k in OWN}
    points = parse_points(own.get("points", DEFAULT_POINTS))
    routes, weathers, out = int(own.get("routes", 10)), own.get("weathers", "[day_clear]"), Path(own.get("out", OUT))
    overrides = [a for a in argv if a.partition("=")[0] not in OWN]
    for frames, epochs, recovery in tqdm(points, desc="closed-loop curve", unit="point"):
        point = measure(frames, epochs, recovery, routes, weathers, overrides)
        merge(out, [point])
        tqdm.write(line(point))


if __name__ == "__main__":
    run(main)  # selfd.cli.base: a SelfdError is one `error:` line (exit 2), Ctrl-C one line
