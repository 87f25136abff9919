"""Prepare a split: render a world preset, or read a real dataset, into a prepared store.

    python -m selfd.data.prepare source=nuscenes_boston out=data/nuscenes_boston-train
    python -m selfd.data.prepare source=web hours=10 out=data/web
    python -m selfd.data.prepare source=nuscenes root=/data/nuscenes split=nuscenes_singapore out=...

World presets are sized by `scale` times the paper's split size (Sec. 4.1), or by `samples`.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Iterator

from tqdm import tqdm

from selfd import cli
from selfd.data.adapters import NAMES as ADAPTERS, get_adapter
from selfd.data.adapters.video import VideoScan
from selfd.data.schema import Sample
from selfd.data.store import Store, StoreWriter
from selfd.errors import SelfdError
from selfd.world.generate import SplitSpec, iter_samples as world_samples
from selfd.world.presets import PRESETS, get_preset
from selfd.world.webvideo import WebSpec, write_web_videos

VAL_FRACTION = 0.25  # a world val split is this share of its train split's size


@dataclass
class PrepareArgs:
    source: str = "nuscenes_boston"  # a world preset, or nuscenes | argoverse | waymo | video
    out: str = ""
    split: str = "train"  # world: train | val; nuscenes: nuscenes_boston | nuscenes_singapore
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
    overwrite: bool = False


def world_spec(args: PrepareArgs) -> SplitSpec:
    preset = get_preset(args.source)
    if args.samples is None and not args.scale > 0:
        raise SelfdError(f"scale must be > 0, got {args.scale}")
    n = args.samples or round(preset.paper_samples * args.scale * (VAL_FRACTION if args.split == "val" else 1))
    return SplitSpec(args.source, args.split, max(1, n), args.size, args.seed)


def source_samples(args: PrepareArgs, scan: VideoScan) -> tuple[Iterator[Sample], int | None]:
    """The samples to store and how many to expect (None when unknown)."""
    if args.source == "web":
        web = WebSpec(args.hours, args.seconds_per_hour, args.video_fps, args.size, args.seed)
        folder = write_web_videos(Path(args.out).with_name(Path(args.out).name + ".videos"), web, args.workers)
        return get_adapter("video").iter_samples(folder, image_size=args.size, fps=args.fps, scan=scan), None
    if args.source in PRESETS:
        spec = world_spec(args)
        return world_samples(spec, args.workers), spec.samples
    if args.source not in ADAPTERS:
        raise SelfdError(f"unknown source {args.source!r}; world presets: {', '.join(PRESETS)}; "
                         f"real data: {', '.join(ADAPTERS)}")
    if not args.root:
        raise SelfdError(f"source={args.source} needs root=<path to the dataset>")
    adapter = get_adapter(args.source)
    if args.source == "video":
        return adapter.iter_samples(args.root, image_size=args.size, fps=args.fps, scan=scan), None
    split = args.split if args.split != "train" else args.source
    return adapter.iter_samples(args.root, split=split, image_size=args.size), None


def prepare(args: PrepareArgs) -> Store:
    if not args.out:
        raise SelfdError("out=<folder of the prepared store> is required")
    scan = VideoScan()
    samples, expected = source_samples(args, scan)
    config = asdict(args) | {"size": list(args.size)}
    with StoreWriter(args.out, source=args.source, config=config, image_size=args.size,
                     encoding=args.encoding, overwrite=args.overwrite) as writer:
        # world splits show their own render bar; other sources get one here
        for sample in tqdm(samples, desc=f"read {args.source}", unit="sample", disable=expected or None):
            writer.add(sample)
        if not len(writer):
            raise SelfdError(f"{args.source}: no samples (split {args.split!r})")
    if scan.skipped:
        print(f"skipped {len(scan.skipped)} unreadable video file(s), e.g. {scan.skipped[0][0]}")
    return Store(args.out)


def main(argv: list[str]) -> Store:
    store = prepare(cli.parse(PrepareArgs, argv))
    print(f"wrote {store.path}: {len(store)} samples, digest {store.digest[:12]}")
    return store


if __name__ == "__main__":
    cli.run(main)
