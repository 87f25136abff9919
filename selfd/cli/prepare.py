"""`selfd-prepare`: render a world preset, or read a real dataset, into a prepared store.

    selfd-prepare source=nuscenes_boston out=data/nuscenes_boston-train
    selfd-prepare source=web hours=10 out=data/web image_size=[128,72]
    selfd-prepare source=nuscenes root=/data/nuscenes split=nuscenes_singapore out=...

`root=` always means a real dataset read by its adapter (nuscenes, argoverse, waymo, video);
without it `source` is a world preset (selfd/data/prepare.py says more).
"""
from __future__ import annotations

from selfd.cli.base import parse, run


def command(argv: list[str]):
    from selfd.data.prepare import PrepareArgs, describe_origin, prepare
    store = prepare(parse(PrepareArgs, argv, __doc__, keys={"image_size": "size"}, old={"size": "image_size"}))
    print(f"wrote {store.path}: {len(store)} samples from {describe_origin(store.origin)}, "
          f"digest {store.digest[:12]}")
    return store


def main() -> None:
    run(command)


if __name__ == "__main__":
    main()
