"""`selfd-measure-vo`: how wrong the VO is, its labels against the world's truth on rendered web
video (selfd/vo/measure.py holds the measured numbers).

    selfd-measure-vo videos=data/web.videos [hfov_deg=65 camera_height=1.5 fps=2]
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

from selfd.cli.base import parse, run


@dataclass
class MeasureArgs:
    videos: str = ""  # a folder of rendered web videos with their .truth.npz (data/web.videos)
    hfov_deg: float | None = None  # the camera the VO assumes (default: VOConfig's, 65 deg)
    camera_height: float | None = None  # metres (default: VOConfig's, 1.5)
    fps: float = 2.0
    true_camera: bool = False  # use each video's true camera instead of the assumed one
    max_videos: int | None = None


def command(argv: list[str]):
    args = parse(MeasureArgs, argv, __doc__)
    from selfd.vo.measure import measure_vo
    from selfd.vo.config import VOConfig
    camera = {"hfov_deg": args.hfov_deg, "camera_height": args.camera_height}
    cfg = VOConfig(**{k: v for k, v in camera.items() if v is not None})
    error = measure_vo(args.videos, cfg, args.fps, true_camera=args.true_camera, max_videos=args.max_videos)
    for key, value in asdict(error).items():
        print(f"{key}: {value:.4g}" if isinstance(value, float) else f"{key}: {value}")
    return error


def main() -> None:
    run(command)


if __name__ == "__main__":
    main()
