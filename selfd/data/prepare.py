"""Prepare a split: render a world preset, or read a real dataset, into a prepared store
(the command is selfd-prepare, selfd/cli/prepare.py).

`root=` always means a real dataset read by its adapter (nuscenes, argoverse, waymo, video);
without it `source` is a world preset, so `source=waymo` alone renders the world's waymo
preset and `source=waymo root=...` reads Waymo v2. `kind=adapter` (what data=real passes)
refuses anything but a real dataset. The manifest's `origin` records which it was.
World presets are sized by `scale` times the paper's split size (Sec. 4.1), or by `samples`.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Iterator

from tqdm import tqdm

from selfd.data.adapters import NAMES as ADAPTERS, get_adapter
from selfd.data.adapters.common import listing
from selfd.data.adapters.video import VideoScan
from selfd.data.schema import Sample
from selfd.data.store import Store, StoreWriter
from selfd.errors import SelfdError
from selfd.world.generate import SplitSpec, iter_samples as world_samples
from selfd.world.presets import PRESETS, get_preset
from selfd.world.webvideo import WebSpec, write_web_videos

VAL_FRACTION = 0.25  # a world val split is this share of its train split's size
WORLD, ADAPTER = "world", "adapter"
# the split stored when split= is not given; nuScenes' split also picks locations (its adapter)
DEFAULT_SPLIT = {WORLD: "train", "nuscenes": "nuscenes", "argoverse": "argoverse", "waymo": "waymo",
                 "video": "web"}


@dataclass
class PrepareArgs:
    source: str = "nuscenes_boston"  # a world preset; with root=: nuscenes | argoverse | waymo | video
    out: str = ""
    # world: train | val; nuscenes: nuscenes_boston | nuscenes_singapore | nuscenes (all);
    # argoverse, waymo, video: the split name stored. Default: DEFAULT_SPLIT.
    split: str | None = None
    kind: str | None = None  # world | adapter: refuse the other kind of source
    scale: float = 0.1  # world: share of the paper's split size
    samples: int | None = None  # world: exact sample count (overrides scale)
    size: tuple[int, int] = (200, 112)  # W x H of stored frames
    seed: int = 0
    workers: int = 2
    encoding: str = "raw"  # raw | jpeg
    root: str | None = None  # real datasets and video folders
    fps: float = 2.0  # video sampling rate
    hours: float = 1.0  # web preset: nominal hours of video
    seconds_per_hour: float = 3600.0  # web preset: driving seconds rendered per nominal hour
    video_fps: float = 10.0  # web preset: frame rate of the rendered mp4s
    clip_seconds: float | None = None  # web preset: every clip this long (None: the preset's 20-30 s)
    time_of_day: str | None = None  # world: every scene at this time of day, a relit twin of the split
    overwrite: bool = False


def _unknown(source: str) -> SelfdError:
    return SelfdError(f"unknown source {source!r}; world presets: {', '.join(PRESETS)}; "
                      f"real data (with root=): {', '.join(ADAPTERS)}")


def source_kind(args: PrepareArgs) -> str:
    """world or adapter: root= always means a real dataset, never a world preset."""
    if args.kind not in (None, WORLD, ADAPTER):
        raise SelfdError(f"kind={args.kind}: expected {WORLD} or {ADAPTER}")
    if args.source not in PRESETS and args.source not in ADAPTERS:
        raise _unknown(args.source)
    if args.root and args.source not in ADAPTERS:
        raise SelfdError(f"source={args.source} is a world preset and reads no root= (root={args.root}); "
                         f"real data: source={' | '.join(ADAPTERS)} root=<path>")
    if not args.root and (args.kind == ADAPTER or args.source not in PRESETS):
        raise SelfdError(f"source={args.source} needs root=<path to the dataset>"
                         + (" (kind=adapter: real data only)" if args.kind == ADAPTER else ""))
    kind = ADAPTER if args.root else WORLD
    if args.kind == WORLD and kind != WORLD:
        raise SelfdError(f"kind=world but source={args.source} root={args.root} is real data")
    if args.time_of_day is not None and (kind != WORLD or args.source == "web"):
        raise SelfdError(f"time_of_day={args.time_of_day} relights a world preset's split; "
                         f"source={args.source} cannot be relit")
    return kind


def split_of(args: PrepareArgs, kind: str) -> str:
    return args.split or DEFAULT_SPLIT[WORLD if kind == WORLD else args.source]


def origin(args: PrepareArgs, kind: str) -> dict:
    """What the store is made from (its manifest's `origin`)."""
    if kind == WORLD:
        return {"kind": WORLD, "name": args.source, "root": None, "files": None, "listing_digest": None,
                "seed": args.seed}
    root = Path(args.root).expanduser().resolve()
    files, digest = listing(root)
    return {"kind": ADAPTER, "name": args.source, "root": str(root), "files": files, "listing_digest": digest}


def world_spec(args: PrepareArgs) -> SplitSpec:
    preset, split = get_preset(args.source), split_of(args, WORLD)
    if args.samples is None and not args.scale > 0:
        raise SelfdError(f"scale must be > 0, got {args.scale}")
    n = args.samples or round(preset.paper_samples * args.scale * (VAL_FRACTION if split == "val" else 1))
    return SplitSpec(args.source, split, max(1, n), args.size, args.seed, time_of_day=args.time_of_day)


def videos_folder(store: Path) -> Path:
    """Where the world's web videos of a prepared store are written: `<store>.videos/` beside it."""
    return store.with_name(store.name + ".videos")


def source_samples(args: PrepareArgs, kind: str, scan: VideoScan) -> tuple[Iterator[Sample], int | None]:
    """The samples to store and how many to expect (None when unknown)."""
    if kind == WORLD and args.source == "web":
        web = WebSpec(args.hours, args.seconds_per_hour, args.video_fps, args.size, args.seed, args.clip_seconds)
        folder = write_web_videos(videos_folder(Path(args.out)), web, args.workers)
        return get_adapter("video").iter_samples(folder, image_size=args.size, fps=args.fps, scan=scan), None
    if kind == WORLD:
        spec = world_spec(args)
        return world_samples(spec, args.workers), spec.samples
    adapter, split = get_adapter(args.source), split_of(args, kind)
    if args.source == "video":
        return adapter.iter_samples(args.root, split=split, image_size=args.size, fps=args.fps, scan=scan), None
    return adapter.iter_samples(args.root, split=split, image_size=args.size), None


def prepare(args: PrepareArgs) -> Store:
    if not args.out:
        raise SelfdError("out=<folder of the prepared store> is required")
    kind, scan = source_kind(args), VideoScan()
    made_of = origin(args, kind)
    samples, expected = source_samples(args, kind, scan)
    config = asdict(args) | {"size": list(args.size)}
    with StoreWriter(args.out, source=args.source, config=config, image_size=args.size, origin=made_of,
                     encoding=args.encoding, overwrite=args.overwrite) as writer:
        # world splits show their own render bar; other sources get one here
        with tqdm(samples, desc=f"read {args.source}", unit="sample", disable=expected or None) as bar:
            for sample in bar:
                writer.add(sample)
        if not len(writer):
            raise SelfdError(f"{args.source}: no samples (split {split_of(args, kind)!r})")
    if scan.skipped:
        print(f"skipped {len(scan.skipped)} unreadable video file(s), e.g. {scan.skipped[0][0]}")
    return Store(args.out)


def describe_origin(made_of: dict | None) -> str:
    if not made_of:
        return "origin not recorded"
    if made_of["kind"] == WORLD:
        return f"world preset {made_of['name']} (seed {made_of['seed']})"
    files = made_of["files"]
    return f"{made_of['name']} data at {made_of['root']} ({files} file{'' if files == 1 else 's'})"


if __name__ == "__main__":  # the command moved to the top floor (selfd/cli/)
    raise SystemExit("error: this command is now selfd-prepare (python -m selfd.cli.prepare)")
