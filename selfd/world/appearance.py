"""How a scene looks: time of day, weather, city palette and sensor effects.

`Appearance` is what a preset draws per scene; `Appearance.lighting` turns it into the
few numbers the renderer needs (sky, sun, haze, night lights, wet road), so the renderer
has no per-condition branches. City palettes are the paper's domain shifts in colour
(Boston brick, Singapore white high-rises, Phoenix sand); "web" is randomised.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from selfd.errors import SelfdError
from selfd.world.scene import BUILDING, MATERIALS, POLE, TREE, VEHICLE, Boxes

RGB = tuple[int, int, int]
TIMES = ("day", "dusk", "night")
WEATHERS = ("clear", "cloudy", "rain")


class AppearanceError(SelfdError):
    """Unknown palette, time of day or weather, or an out-of-range effect."""


@dataclass(frozen=True)
class Palette:
    """Day-light base colours of one city; ground colours follow scene.MATERIALS order."""

    name: str
    ground: tuple[RGB, ...]  # grass, sidewalk, road, marking, kerb, crosswalk
    sky_top: RGB
    sky_bottom: RGB
    buildings: tuple[RGB, ...]  # facade colours a town draws from (jittered)
    vehicles: tuple[RGB, ...]
    tree: RGB
    pole: RGB = (85, 85, 90)

    def __post_init__(self):
        if len(self.ground) != len(MATERIALS):
            raise AppearanceError(f"palette {self.name!r}: needs {len(MATERIALS)} ground colours "
                                  f"({', '.join(MATERIALS)}), got {len(self.ground)}")


_CARS = ((200, 200, 205), (30, 30, 35), (140, 140, 145), (150, 30, 30), (40, 60, 120),
         (235, 235, 235), (90, 95, 100))
PALETTES = {
    "boston": Palette("boston", ((70, 100, 55), (150, 147, 140), (92, 92, 95), (228, 228, 222),
                                 (165, 162, 155), (220, 220, 214)),
                      (95, 140, 200), (195, 212, 230),
                      ((150, 70, 55), (125, 80, 62), (172, 102, 80), (140, 138, 135), (190, 175, 150)),
                      _CARS, (62, 100, 48)),
    "singapore": Palette("singapore", ((52, 128, 52), (170, 168, 160), (62, 63, 66), (232, 232, 226),
                                       (200, 200, 195), (235, 235, 230)),
                         (120, 160, 210), (212, 222, 232),
                         ((236, 236, 230), (220, 226, 236), (242, 222, 200), (200, 230, 220),
                          (230, 205, 212)), _CARS, (38, 118, 40)),
    "pittsburgh": Palette("pittsburgh", ((82, 108, 62), (160, 155, 148), (100, 99, 100),
                                         (220, 215, 195), (150, 148, 142), (210, 208, 200)),
                          (110, 145, 190), (200, 208, 218),
                          ((132, 86, 70), (110, 100, 92), (160, 150, 135), (92, 92, 96), (150, 110, 85)),
                          _CARS, (70, 104, 50)),
    "phoenix": Palette("phoenix", ((184, 160, 122), (202, 188, 162), (106, 101, 96), (235, 232, 220),
                                   (190, 182, 168), (225, 222, 212)),
                       (70, 130, 212), (200, 216, 236),
                       ((216, 190, 150), (200, 170, 130), (230, 212, 182), (182, 142, 102),
                        (210, 200, 185)), _CARS, (92, 112, 62)),
}
ALIASES = {"argoverse": "pittsburgh", "waymo": "phoenix", "nuscenes_boston": "boston",
           "nuscenes_singapore": "singapore"}


def random_palette(rng: np.random.Generator) -> Palette:
    """A web video's city: a named palette re-lit (brightness), tinted and jittered."""
    base = PALETTES[rng.choice(sorted(PALETTES))]
    tint = rng.normal(0, 8, 3)

    def jit(c: RGB, hue: float = 6.0) -> RGB:
        c = np.asarray(c) * rng.uniform(0.75, 1.25) + tint + rng.normal(0, hue, 3)
        return tuple(int(v) for v in np.clip(c, 0, 255))

    return Palette("web", tuple(jit(c) for c in base.ground), jit(base.sky_top), jit(base.sky_bottom),
                   tuple(jit(c, 30) for c in base.buildings), base.vehicles, jit(base.tree, 12),
                   jit(base.pole))


def get_palette(name: str, rng: np.random.Generator | None = None) -> Palette:
    """Named city palette (aliases: argoverse, waymo, nuscenes_*); "web" draws one from rng."""
    if name == "web":
        if rng is None:
            raise AppearanceError("palette 'web' is random: pass an rng")
        return random_palette(rng)
    key = ALIASES.get(name, name)
    if key not in PALETTES:
        raise AppearanceError(f"unknown city palette {name!r}; known: "
                              f"{', '.join(sorted(PALETTES) + sorted(ALIASES) + ['web'])}")
    return PALETTES[key]


def box_colors(palette: Palette, kind: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Base colours (uint8 N x 3) for boxes of the given kinds, drawn from the city palette."""
    kind = np.asarray(kind)
    out = np.zeros((len(kind), 3))
    for k, choices, jitter in ((BUILDING, palette.buildings, 14), (VEHICLE, palette.vehicles, 8),
                               (TREE, (palette.tree,), 12), (POLE, (palette.pole,), 6)):
        idx = np.flatnonzero(kind == k)
        pick = np.asarray(choices, float)[rng.integers(0, len(choices), len(idx))]
        out[idx] = pick + rng.normal(0, jitter, (len(idx), 3))
    return np.clip(out, 0, 255).astype(np.uint8)


def paint_boxes(boxes: Boxes, palette: Palette, rng: np.random.Generator) -> Boxes:
    """Copy of boxes coloured from the palette (the renderer uses Boxes.color as base colour)."""
    return replace(boxes, color=box_colors(palette, boxes.kind, rng))


@dataclass(frozen=True)
class Lighting:
    """Renderer inputs derived from an Appearance; colours RGB floats 0..255."""

    sky_top: np.ndarray
    sky_bottom: np.ndarray  # also the haze colour
    sun: np.ndarray  # RGB gain on base colours (ambient + sun, tinted)
    contrast: float  # face shading by orientation, 0 flat .. 1 strong
    fog_distance: float  # metres where haze covers 63 %
    headlights: float  # gain of the ego's and other vehicles' lights
    street_lights: float  # gain of street-light pools and lamp heads
    wet: float  # road sheen 0..1
    lit_windows: float  # share of building windows lit
    lamp_share: float = 0.0  # share of street lights that work (whole stretches of road stay dark)
    glare: float = 0.0  # halo strength around bright lights (lens and windscreen scatter)


# Per time of day: sun gain RGB, face contrast, haze (m), headlight, street-light, lit windows,
# working street lights, glare. Night: the far field sinks into the dark haze within ~50 m, and
# only some roads are lit, so beyond the headlights the layout is hard to see, as in real night video.
_TIME = {"day": ((1.0, 1.0, 1.0), 0.6, 260.0, 0.0, 0.0, 0.0, 0.0, 0.0),
         "dusk": ((0.72, 0.55, 0.44), 0.7, 160.0, 0.5, 0.45, 0.3, 0.6, 0.3),
         "night": ((0.055, 0.058, 0.075), 0.1, 50.0, 1.0, 1.0, 0.2, 0.35, 1.0)}
# Sensor noise (grey levels) drawn per scene: a camera's gain rises as the light falls.
_NOISE = {"day": (1.0, 4.0), "dusk": (2.0, 6.0), "night": (6.0, 12.0)}
_DUSK_SKY = ((62, 70, 122), (246, 150, 86))
_NIGHT_SKY = ((5, 7, 16), (24, 25, 36))
_CLOUD_GREY = {"day": 182.0, "dusk": 118.0, "night": 20.0}
# Per weather: sun factor, contrast factor, haze factor, sky greyness, wetness.
_WEATHER = {"clear": (1.0, 1.0, 1.0, 0.0, 0.0), "cloudy": (0.85, 0.4, 0.6, 0.85, 0.0),
            "rain": (0.62, 0.3, 0.3, 0.95, 1.0)}


@dataclass(frozen=True)
class Appearance:
    """Per-scene look; effects are in grey levels (noise), pixels (blur) or 0..1 (rain)."""

    palette: Palette
    time_of_day: str = "day"
    weather: str = "clear"
    noise_std: float = 2.0  # Gaussian sensor noise, grey levels
    rain_intensity: float = 0.6  # streak density 0..1, used when weather == "rain"
    blur: float = 0.0  # Gaussian blur sigma, pixels
    exposure: float = 1.0  # linear gain before gamma
    gamma: float = 1.0

    def __post_init__(self):
        if self.time_of_day not in TIMES:
            raise AppearanceError(f"unknown time_of_day {self.time_of_day!r}; choose from {TIMES}")
        if self.weather not in WEATHERS:
            raise AppearanceError(f"unknown weather {self.weather!r}; choose from {WEATHERS}")
        if not (self.noise_std >= 0 and self.blur >= 0 and 0 <= self.rain_intensity <= 1
                and self.exposure > 0 and self.gamma > 0):
            raise AppearanceError(f"appearance effects out of range: noise_std={self.noise_std}, "
                                  f"blur={self.blur}, rain_intensity={self.rain_intensity}, "
                                  f"exposure={self.exposure}, gamma={self.gamma}")

    @cached_property
    def lighting(self) -> Lighting:
        sun, contrast, fog, head, street, lit, lamps, glare = _TIME[self.time_of_day]
        sun_f, contrast_f, fog_f, grey, wet = _WEATHER[self.weather]
        sky = {"day": (self.palette.sky_top, self.palette.sky_bottom), "dusk": _DUSK_SKY,
               "night": _NIGHT_SKY}[self.time_of_day]
        cloud = np.full(3, _CLOUD_GREY[self.time_of_day] * (1.0 - 0.25 * wet))
        top, bottom = ((1 - grey) * np.asarray(c, float) + grey * cloud for c in sky)
        return Lighting(top, bottom, np.asarray(sun) * sun_f, contrast * contrast_f, fog * fog_f,
                        head, street, wet, lit, lamps, glare)


def random_appearance(rng: np.random.Generator, time_probs: dict[str, float] | None,
                      weather_probs: dict[str, float] | None, palette: Palette,
                      noise_std: tuple[float, float] | None = None,
                      exposure: tuple[float, float] = (0.85, 1.15),
                      gamma: tuple[float, float] = (0.9, 1.1),
                      blur: tuple[float, float] = (0.0, 0.6)) -> Appearance:
    """Draw one scene's conditions, e.g. time_probs {"day": 0.74, "night": 0.26} (None: day,
    clear); probabilities are normalised, effect ranges are uniform (noise_std None: by time of day)."""
    def pick(probs: dict[str, float] | None, names: tuple[str, ...]) -> str:
        probs = probs or {names[0]: 1.0}
        unknown = set(probs) - set(names)
        if unknown or sum(probs.values()) <= 0:
            raise AppearanceError(f"bad probabilities {probs}; keys from {names}, positive sum")
        keys = list(probs)
        p = np.asarray([probs[k] for k in keys], float)
        return keys[rng.choice(len(keys), p=p / p.sum())]

    time, weather = pick(time_probs, TIMES), pick(weather_probs, WEATHERS)
    rain = weather == "rain"
    return Appearance(palette, time, weather, noise_std=float(rng.uniform(*(noise_std or _NOISE[time]))),
                      rain_intensity=float(rng.uniform(0.3, 1.0)) if rain else 0.0,
                      blur=float(rng.uniform(*blur)) + (0.5 if rain else 0.0),
                      exposure=float(rng.uniform(*exposure)), gamma=float(rng.uniform(*gamma)))
