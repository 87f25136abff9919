"""`selfd-preview`: a contact sheet of a world preset, frames with their waypoints on a BEV inset.

    selfd-preview source=nuscenes_singapore out=reports/preview.png image_size=[200,112]
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from selfd.cli.base import parse, run
from selfd.errors import SelfdError


@dataclass
class PreviewArgs:
    source: str = "nuscenes_boston"  # a world preset
    out: str = "preview.png"
    scenes: int = 12  # one frame from each of this many scenes
    image_size: tuple[int, int] = (200, 112)  # W x H of the rendered frames
    seed: int = 0
    split: str = "train"


def command(argv: list[str]) -> Path:
    args = parse(PreviewArgs, argv, __doc__, old={"preset": "source", "size": "image_size"})
    import cv2

    from selfd.world.generate import SplitSpec
    from selfd.world.preview import contact_sheet, pick_frames
    spec = SplitSpec(args.source, args.split, samples=1, image_size=args.image_size, seed=args.seed)
    picked = pick_frames(spec, args.scenes)
    out = Path(args.out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SelfdError(f"{out}: cannot create its folder ({exc.strerror})") from None
    sheet = cv2.cvtColor(contact_sheet(picked), cv2.COLOR_RGB2BGR)
    tmp = out.with_name(out.name + ".tmp.png")
    if not cv2.imwrite(str(tmp), sheet):
        raise SelfdError(f"{out}: cannot write the image")
    tmp.replace(out)
    print(f"wrote {out} ({len(picked)} frames of {args.source})")
    return out


def main() -> None:
    run(command)


if __name__ == "__main__":
    main()
