"""Contact sheet of a world preset: frames with their future waypoints on a BEV inset (the
command is selfd-preview, selfd/cli/preview.py)."""
from __future__ import annotations

import cv2
import numpy as np

from selfd.data.schema import COMMANDS, Sample
from selfd.world.generate import SplitSpec, render_scene

SCALE = 2  # frames are shown at twice their rendered size
BEV_RANGE = (-6.0, 6.0, -2.0, 22.0)  # y left..right, x back..forward, metres


def bev_inset(sample: Sample, size: int) -> np.ndarray:
    """Top-down panel, forward up, metres: ego box, other vehicles at t+dt, the waypoints."""
    panel = np.full((size, size, 3), 30, np.uint8)
    ymin, ymax, xmin, xmax = BEV_RANGE
    px = lambda x, y: (int((ymax - y) / (ymax - ymin) * (size - 1)),  # noqa: E731
                       int((xmax - x) / (xmax - xmin) * (size - 1)))
    if sample.agents is not None and len(sample.agents[0]):
        for x, y, yaw, length, width in sample.agents[0]:
            c, s = np.cos(yaw), np.sin(yaw)
            corners = [(x + c * a - s * b, y + s * a + c * b) for a, b in
                       ((length / 2, width / 2), (-length / 2, width / 2),
                        (-length / 2, -width / 2), (length / 2, -width / 2))]
            cv2.fillPoly(panel, [np.array([px(*p) for p in corners], np.int32)], (170, 90, 60))
    cv2.rectangle(panel, px(2.25, 0.95), px(-2.25, -0.95), (90, 170, 240), -1)
    if sample.waypoints is not None:
        pts = [px(0.0, 0.0)] + [px(float(x), float(y)) for x, y in sample.waypoints]
        cv2.polylines(panel, [np.array(pts, np.int32)], False, (80, 230, 80), 1, cv2.LINE_AA)
        for p in pts[1:]:
            cv2.circle(panel, p, 2, (255, 255, 255), -1, cv2.LINE_AA)
    return panel


def tile(sample: Sample) -> np.ndarray:
    img = cv2.resize(sample.image, None, fx=SCALE, fy=SCALE, interpolation=cv2.INTER_NEAREST)
    inset = bev_inset(sample, img.shape[0] // 2)
    img[: inset.shape[0], -inset.shape[1]:] = inset
    m = sample.meta
    label = (f"{sample.speed:4.1f} m/s  {COMMANDS[sample.command]}  {m['time_of_day']}/{m['weather']}"
             if sample.waypoints is not None else f"unlabelled  {m['time_of_day']}/{m['weather']}")
    cv2.rectangle(img, (0, img.shape[0] - 16), (img.shape[1], img.shape[0]), (0, 0, 0), -1)
    cv2.putText(img, label, (4, img.shape[0] - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                (255, 255, 255), 1, cv2.LINE_AA)
    return img


def contact_sheet(samples: list[Sample], columns: int = 3) -> np.ndarray:
    tiles = [tile(s) for s in samples]
    tiles += [np.zeros_like(tiles[0])] * (-len(tiles) % columns)
    rows = [np.hstack(tiles[i:i + columns]) for i in range(0, len(tiles), columns)]
    return np.vstack(rows)


def pick_frames(spec: SplitSpec, scenes: int) -> list[Sample]:
    """A frame from the middle of each of the first `scenes` scenes of `spec`."""
    spec.check()
    picked = []
    for scene in range(scenes):
        frames = render_scene(spec, scene)
        picked.append(frames[(7 * scene + len(frames) // 3) % len(frames)])
    return picked


if __name__ == "__main__":  # the command moved to the top floor (selfd/cli/)
    raise SystemExit("error: this command is now selfd-preview (python -m selfd.cli.preview)")
