"""Procedural stereo pairs with exact disparity, so training needs no download.

A scene is a stack of layers (a background, sometimes a floor, random ellipses, convex
polygons and thin bars), each textured with a photograph that scikit-image ships, a periodic
pattern or a flat color. A 3-D plane projects to a disparity that is affine in the image,
d(x, y) = a·x + b·y + c, so the right view inverts x_r = x_l − d(x_l, y) in closed form; curved
layers add smooth Gaussian bumps to the plane and invert it by a fixed-point iteration that
contracts because |∂d/∂x| < 0.5. A z-buffer on disparity (larger is nearer) resolves
occlusions in each view. The elements beyond plain planes answer the bundled weights'
failures on the real Motorcycle pair: a strongly slanted floor, thin spokes and slats,
periodic and textureless surfaces, near objects. The Middlebury Motorcycle pair that
scikit-image also ships is the project's held-out check and is never used here.
"""

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import List, Optional, Sequence, Tuple

import cv2
import numpy as np

# Photographs and scans in skimage/data used as textures. Motorcycle is deliberately absent.
TEXTURE_FILES = (
    "astronaut.png", "brick.png", "camera.png", "cell.png", "chelsea.png",
    "chessboard_GRAY.png", "coffee.png", "coins.png", "color.png", "grass.png", "gravel.png",
    "hubble_deep_field.jpg", "ihc.png", "moon.png", "page.png", "retina.jpg", "rocket.jpg",
    "text.png",
)


def skimage_data_dir() -> Path:
    """Locate the installed skimage/data folder without importing skimage.data (it may fetch)."""
    import importlib.util

    spec = importlib.util.find_spec("skimage")
    if spec is None or spec.origin is None:
        raise RuntimeError(
            "scikit-image is not installed; the synthetic dataset textures come from its "
            "sample images. Install it with `pip install scikit-image`."
        )
    return Path(spec.origin).parent / "data"


@lru_cache(maxsize=1)
def load_textures() -> Tuple[np.ndarray, ...]:
    """Read the sample photographs once per process as float32 RGB arrays."""
    folder = skimage_data_dir()
    textures = []
    for name in TEXTURE_FILES:
        image = cv2.imread(str(folder / name), cv2.IMREAD_COLOR)
        if image is None:
            raise RuntimeError(f"cannot read texture {folder / name}; reinstall scikit-image")
        textures.append(cv2.cvtColor(image, cv2.COLOR_BGR2RGB).astype(np.float32))
    return tuple(textures)


@dataclass(frozen=True)
class SyntheticConfig:
    """Ranges the random scenes are drawn from (disparities in pixels of the output size).

    Probabilities are per scene (floor, flat background, near object) or per foreground
    layer (thin, curved, periodic; curved also for the background).
    """

    height: int = 192
    width: int = 384
    min_layers: int = 2
    max_layers: int = 12
    min_disparity_span: float = 8.0
    max_disparity: float = 128.0
    max_slant: float = 0.2
    textureless_probability: float = 0.1
    non_lambertian_probability: float = 0.25
    ground_probability: float = 0.3
    ground_slope: Tuple[float, float] = (0.15, 0.6)  # floor disparity gained per row, px
    thin_probability: float = 0.2
    thin_width: Tuple[float, float] = (1.0, 6.0)  # rods, slats and spokes, px
    curved_probability: float = 0.3
    max_bump_slope: float = 0.2  # largest |∂d/∂x| the bumps add to the plane's
    periodic_probability: float = 0.15
    periodic_period: Tuple[float, float] = (3.0, 24.0)  # stripes and checks, px
    flat_background_probability: float = 0.1
    near_probability: float = 0.15
    near_max_disparity: float = 188.0  # below the loss's 192, so near objects supervise

    def __post_init__(self):
        """Reject ranges that cannot produce a valid scene."""
        if self.height < 8 or self.width < 8:
            raise ValueError(f"synthetic size {self.height}x{self.width} is too small (>= 8x8)")
        if not 0 < self.min_disparity_span <= self.max_disparity <= self.near_max_disparity:
            raise ValueError("need 0 < min_disparity_span <= max_disparity <= "
                             "near_max_disparity")
        if not (0 <= self.max_slant and 0 <= self.max_bump_slope
                and self.max_slant + self.max_bump_slope < 0.5):
            raise ValueError("max_slant + max_bump_slope must be in [0, 0.5) so the right view "
                             "stays one-to-one")
        if not 1 <= self.min_layers <= self.max_layers:
            raise ValueError("need 1 <= min_layers <= max_layers")
        for name, low in (("ground_slope", 0.0), ("thin_width", 0.5), ("periodic_period", 2.0)):
            first, last = getattr(self, name)
            if not low < first <= last:
                raise ValueError(f"{name} must be an ordered range above {low}, got "
                                 f"{getattr(self, name)}")


# Fixed-point steps of the curved layers' inverse stop below this change (px).
INVERSE_TOLERANCE = 1e-4


@dataclass
class Layer:
    """One surface: disparity (a plane, plus bumps when curved), outline, appearance.

    Outlines, in left-image coordinates: "full"; "ellipse" (cx, cy, rx, ry, angle);
    "polygon" (convex vertices); "ground", where the disparity reaches the horizon's
    (shape_params[0]); "bars", segments (x0, y0, x1, y1, half width) one per row.
    """

    plane: Tuple[float, float, float]  # (a, b, c): d = a*x + b*y + c
    shape: str
    shape_params: np.ndarray
    texture: Optional[np.ndarray]  # None means a pattern or a flat color
    color: np.ndarray
    texture_affine: np.ndarray  # 2x3: surface (x, y, 1) -> texture (u, v)
    right_gain: float = 1.0  # view-dependent brightness of the right view
    highlight: Optional[np.ndarray] = None  # (x, y, radius, strength) in image coordinates
    highlight_shift: float = 0.0  # extra right-view shift that does not follow the surface
    bumps: Optional[np.ndarray] = None  # rows (x, y, amplitude, sigma_u, sigma_v, angle)
    pattern: Optional[Tuple[float, bool, np.ndarray]] = None  # (period, checks, 2nd color)
    perspective: Optional[Tuple[float, float, float]] = None  # floor texture (cx, d_ref, k)
    kind: str = "object"  # background, ground, object, thin or near (for tests and previews)

    def _bump_height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Sum the layer's anisotropic Gaussian bumps at left-image coordinates."""
        height = np.zeros(np.broadcast(x, y).shape)
        for bx, by, amplitude, sigma_u, sigma_v, angle in self.bumps:
            cos, sin = np.cos(angle), np.sin(angle)
            u = ((x - bx) * cos + (y - by) * sin) / sigma_u
            v = (-(x - bx) * sin + (y - by) * cos) / sigma_v
            height = height + amplitude * np.exp(-0.5 * (u * u + v * v))
        return height

    def disparity(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Evaluate the layer's disparity at left-image coordinates."""
        a, b, c = self.plane
        plane = a * x + b * y + c
        return plane if self.bumps is None else plane + self._bump_height(x, y)

    def left_x_from_right(self, x_right: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Invert x_r = x_l − d(x_l, y) for this surface, exactly (to INVERSE_TOLERANCE).

        The plane part inverts in closed form; bumps are solved by iterating
        x ← (x_r + b·y + c + bumps(x, y)) / (1 − a), a contraction with factor
        L = max_bump_slope / (1 − max_slant) < 0.5 (0.25 by default), so it converges from
        the plane's solution. A point stops once its step is below INVERSE_TOLERANCE, which
        bounds its remaining error by L / (1 − L) < 1 times that; far from the bumps it stops
        at once.
        """
        a, b, c = self.plane
        x_left = (x_right + b * y + c) / (1.0 - a)
        if self.bumps is None:
            return x_left
        shape = x_left.shape
        x_right, y = (np.broadcast_to(v, shape).ravel() for v in (x_right, y))
        x_left = x_left.ravel().copy()
        active = np.arange(x_left.size)
        while active.size:
            xa, ya = x_left[active], y[active]
            step = (x_right[active] + b * ya + c + self._bump_height(xa, ya)) / (1.0 - a) - xa
            x_left[active] = xa + step
            active = active[np.abs(step) >= INVERSE_TOLERANCE]
        return x_left.reshape(shape)

    def covers(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether left-image points (x, y) lie on this layer's outline."""
        if self.shape == "full":
            return np.ones(np.broadcast(x, y).shape, dtype=bool)
        if self.shape == "ground":
            return self.disparity(x, y) >= self.shape_params[0]
        if self.shape == "ellipse":
            cx, cy, rx, ry, angle = self.shape_params
            cos, sin = np.cos(angle), np.sin(angle)
            u = (x - cx) * cos + (y - cy) * sin
            v = -(x - cx) * sin + (y - cy) * cos
            return (u / rx) ** 2 + (v / ry) ** 2 <= 1.0
        if self.shape == "bars":
            return self._covers_bars(x, y)
        # Convex polygon, counter-clockwise in (x, y): inside when left of every edge.
        vertices = self.shape_params
        inside = np.ones(np.broadcast(x, y).shape, dtype=bool)
        for (x0, y0), (x1, y1) in zip(vertices, np.roll(vertices, -1, axis=0)):
            inside &= (x1 - x0) * (y - y0) - (y1 - y0) * (x - x0) >= 0.0
        return inside

    def _covers_bars(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Points within a segment's half width of it; tested inside the bounding box only."""
        x, y = np.broadcast_arrays(x, y)
        segments = self.shape_params
        reach = segments[:, 4].max()
        inside = np.zeros(x.shape, dtype=bool)
        box = ((x >= segments[:, [0, 2]].min() - reach) & (x <= segments[:, [0, 2]].max() + reach)
               & (y >= segments[:, [1, 3]].min() - reach)
               & (y <= segments[:, [1, 3]].max() + reach))
        px, py = x[box], y[box]
        hit = np.zeros(px.shape, dtype=bool)
        for x0, y0, x1, y1, half in segments:
            dx, dy = x1 - x0, y1 - y0
            t = np.clip(((px - x0) * dx + (py - y0) * dy) / (dx * dx + dy * dy), 0.0, 1.0)
            hit |= (px - x0 - t * dx) ** 2 + (py - y0 - t * dy) ** 2 <= half * half
        inside[box] = hit
        return inside

    def appearance(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Surface color at left-image coordinates (the texture is glued to the surface)."""
        if self.texture is None and self.pattern is None:
            return np.broadcast_to(self.color, x.shape + (3,)).astype(np.float32)
        if self.perspective is not None:
            # Floor coordinates: lateral ∝ x/d and depth ∝ 1/d, at unit scale on the
            # reference (bottom) row; the compression stops at 4x so the horizon is no noise.
            cx, d_ref, depth_scale = self.perspective
            d = np.maximum(self.disparity(x, y), 0.25 * d_ref)
            x, y = (x - cx) * d_ref / d, depth_scale * (1 / d_ref - 1 / d)
        m = self.texture_affine
        u = (m[0, 0] * x + m[0, 1] * y + m[0, 2]).astype(np.float32)
        v = (m[1, 0] * x + m[1, 1] * y + m[1, 2]).astype(np.float32)
        if self.pattern is not None:
            period, checks, other = self.pattern
            wave = np.sin(2 * np.pi / period * u)
            if checks:
                wave = wave * np.sin(2 * np.pi / period * v)
            mix = (0.5 + 0.5 * np.tanh(2.0 * wave) / np.tanh(2.0))[..., None]
            return (self.color + (other - self.color) * mix).astype(np.float32)
        return cv2.remap(self.texture, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)

    def highlight_term(self, x: np.ndarray, y: np.ndarray, right_view: bool) -> np.ndarray:
        """Additive specular spot at image coordinates, shifted differently in the right view."""
        if self.highlight is None:
            return np.zeros(x.shape, dtype=np.float32)
        hx, hy, radius, strength = self.highlight
        if right_view:
            hx = hx - self.disparity(hx, hy) - self.highlight_shift
        return (strength * np.exp(-((x - hx) ** 2 + (y - hy) ** 2) / (2 * radius**2))).astype(
            np.float32
        )


@dataclass
class SyntheticView:
    """A rendered pair with the bookkeeping that lets tests check it.

    `disparity` is the left-view disparity (float32, pixels); `non_occluded` marks left pixels
    whose surface point is visible in the right image (and inside it). `left_layer` and
    `right_layer` give the visible layer index per pixel of each view.
    """

    left: np.ndarray
    right: np.ndarray
    disparity: np.ndarray
    non_occluded: np.ndarray
    left_layer: np.ndarray
    right_layer: np.ndarray
    layers: List[Layer] = field(repr=False, default_factory=list)


def _random_plane(rng, config, x_range, y_range, low, high) -> Tuple[float, float, float]:
    """Draw a slanted plane whose disparity stays in [low, high] over the given box."""
    centre = rng.uniform(low, high)
    a = rng.uniform(-config.max_slant, config.max_slant) * rng.random()
    b = rng.uniform(-config.max_slant, config.max_slant) * rng.random()
    xc, yc = np.mean(x_range), np.mean(y_range)
    corners = [a * (x - xc) + b * (y - yc) for x in x_range for y in y_range]
    # Shrink the slant until every corner of the box stays inside [low, high].
    spread_up, spread_down = max(corners), -min(corners)
    shrink = 1.0
    if spread_up > 0:
        shrink = min(shrink, (high - centre) / spread_up)
    if spread_down > 0:
        shrink = min(shrink, (centre - low) / spread_down)
    a, b = a * shrink, b * shrink
    return float(a), float(b), float(centre - a * xc - b * yc)


def _curve(rng, config, layer: Layer, x_range, y_range, low, high) -> Layer:
    """Add one to three Gaussian bumps, then fit the disparity back into [low, high].

    Each bump's steepest x-slope is |amplitude| / (min sigma · √e); their sum stays within
    max_bump_slope, which keeps the right view one-to-one and the inverse contracting.
    """
    count = int(rng.integers(1, 4))
    side = max(x_range[1] - x_range[0], y_range[1] - y_range[0])
    bumps = np.column_stack([
        rng.uniform(*x_range, count), rng.uniform(*y_range, count),
        rng.uniform(-1.0, 1.0, count),
        rng.uniform(0.1, 0.5, count) * side, rng.uniform(0.1, 0.5, count) * side,
        rng.uniform(0, np.pi, count),
    ])
    steepest = np.abs(bumps[:, 2]) / (np.minimum(bumps[:, 3], bumps[:, 4]) * np.sqrt(np.e))
    bumps[:, 2] *= config.max_bump_slope * rng.uniform(0.3, 1.0) / steepest.sum()
    layer.bumps = bumps
    # Scale and shift the whole surface (plane and bumps alike, so slopes only shrink) until
    # it fits [low, high] on a grid over the box and at the bump centres, with a margin.
    grid_x, grid_y = np.meshgrid(np.linspace(*x_range, 33), np.linspace(*y_range, 33))
    d = np.concatenate([layer.disparity(grid_x, grid_y).ravel(),
                        layer.disparity(bumps[:, 0], bumps[:, 1])])
    margin = 0.02 * (high - low)
    low, high = low + margin, high - margin
    scale = min(1.0, (high - low) / max(d.max() - d.min(), 1e-9))
    shift = float(np.clip((1 - scale) * 0.5 * (d.max() + d.min()),
                          low - scale * d.min(), high - scale * d.max()))
    a, b, c = layer.plane
    layer.plane = (a * scale, b * scale, c * scale + shift)
    bumps[:, 2] *= scale
    return layer


def _random_outline(rng, height, width, x_span=(-0.1, 1.1)
                    ) -> Tuple[str, np.ndarray, Tuple, Tuple]:
    """Draw an ellipse or convex polygon and the bounding box its plane must respect.

    The centre's x lies in `x_span`, fractions of the width.
    """
    cx, cy = rng.uniform(*x_span) * width, rng.uniform(-0.1, 1.1) * height
    size = min(height, width) * rng.uniform(0.08, 0.6)
    if rng.random() < 0.5:
        rx, ry = size * rng.uniform(0.4, 1.2), size * rng.uniform(0.4, 1.2)
        params = np.array([cx, cy, rx, ry, rng.uniform(0, np.pi)])
        reach = max(rx, ry)
        return "ellipse", params, (cx - reach, cx + reach), (cy - reach, cy + reach)
    points = rng.normal(size=(int(rng.integers(3, 9)), 2)) * size * 0.6 + [cx, cy]
    hull = cv2.convexHull(points.astype(np.float32), clockwise=False)[:, 0, :].astype(np.float64)
    if len(hull) < 3:
        hull = np.array([[cx - size, cy - size], [cx + size, cy - size], [cx, cy + size]])
    # Order counter-clockwise in (x, y) so `covers` uses one sign convention.
    area = np.sum(hull[:, 0] * np.roll(hull[:, 1], -1) - np.roll(hull[:, 0], -1) * hull[:, 1])
    if area < 0:
        hull = hull[::-1]
    return ("polygon", hull, (hull[:, 0].min(), hull[:, 0].max()),
            (hull[:, 1].min(), hull[:, 1].max()))


def _parallel_bars(centre, angle, count, length, half, gap) -> List[Tuple]:
    """Segments side by side across `angle` (slats of a bench, a fence or a grille)."""
    direction = np.array([np.cos(angle), np.sin(angle)])
    normal = np.array([-direction[1], direction[0]])
    pitch = 2 * half + gap
    bars = []
    for k in range(count):
        middle = centre + (k - (count - 1) / 2) * pitch * normal
        start, end = middle - 0.5 * length * direction, middle + 0.5 * length * direction
        bars.append((*start, *end, half))
    return bars


def _random_bars(rng, config, height, width) -> Tuple[np.ndarray, Tuple, Tuple]:
    """Draw thin structures: rods, slats, a grille or a spoked wheel, and their bounding box.

    Widths come from config.thin_width; gaps between neighbours are at least a width, so
    every bar stays thin in the image.
    """
    def half():
        return 0.5 * rng.uniform(*config.thin_width)

    centre = rng.uniform(0, 1, 2) * [width, height]
    side = min(height, width)
    kind = rng.choice(["rods", "slats", "grille", "wheel"])
    if kind == "rods":
        bars = []
        for _ in range(int(rng.integers(1, 5))):
            middle = rng.uniform(0, 1, 2) * [width, height]
            angle, length = rng.uniform(0, np.pi), rng.uniform(0.2, 0.9) * max(height, width)
            offset = 0.5 * length * np.array([np.cos(angle), np.sin(angle)])
            bars.append((*(middle - offset), *(middle + offset), half()))
    elif kind in ("slats", "grille"):
        h = half()
        angle, length = rng.uniform(0, np.pi), rng.uniform(0.3, 0.9) * max(height, width)
        count, gap = int(rng.integers(3, 11)), rng.uniform(max(1.5, 2 * h), 6 * h + 6)
        bars = _parallel_bars(centre, angle, count, length, h, gap)
        if kind == "grille":
            bars += _parallel_bars(centre, angle + np.pi / 2, count, length, h, gap)
    else:
        radius, rim, spoke = rng.uniform(0.15, 0.45) * side, half(), half()
        spokes = int(rng.integers(6, 25))
        # Spokes start where neighbours are two widths apart, so the hub stays open.
        hub = min(0.5 * radius, spokes * 2 * spoke / np.pi + 2)
        corners = np.linspace(0, 2 * np.pi, 33)
        ring = centre + radius * np.column_stack([np.cos(corners), np.sin(corners)])
        bars = [(*ring[k], *ring[k + 1], rim) for k in range(32)]
        for angle in rng.uniform(0, 2 * np.pi) + np.arange(spokes) * 2 * np.pi / spokes:
            ray = np.array([np.cos(angle), np.sin(angle)])
            bars.append((*(centre + hub * ray), *(centre + radius * ray), spoke))
    bars = np.array(bars, dtype=np.float64)
    reach = bars[:, 4].max()
    return (bars, (bars[:, [0, 2]].min() - reach, bars[:, [0, 2]].max() + reach),
            (bars[:, [1, 3]].min() - reach, bars[:, [1, 3]].max() + reach))


def _random_ground(rng, config, low, high) -> Layer:
    """Draw a floor seen from above: disparity grows by config.ground_slope px per row.

    The floor covers the image below its horizon, where its disparity is drawn like the
    background's; the horizon is lowered when needed so the bottom corners stay within
    max_disparity.
    """
    height, width = config.height, config.width
    slope = rng.uniform(*config.ground_slope)
    tilt = rng.uniform(-0.25, 0.25) * config.max_slant  # a slightly rolled camera
    horizon_disparity = rng.uniform(low, low + 0.3 * (high - low))
    rows = (config.max_disparity - horizon_disparity - abs(tilt) * width / 2) / slope
    horizon = max(rng.uniform(0.2, 0.7) * height, height - 1 - rows)
    c = horizon_disparity - slope * horizon - tilt * width / 2
    layer = Layer((float(tilt), float(slope), float(c)), "ground", np.array([horizon_disparity]),
                  None, np.zeros(3, np.float32), np.zeros((2, 3)), kind="ground")
    bottom = float(layer.disparity(width / 2, height - 1))
    layer.perspective = (width / 2, bottom, bottom ** 2 / slope)
    return layer


def _random_appearance(rng, config, textures, layer: Layer, height, width,
                       textureless_probability: float) -> Layer:
    """Attach a texture, a periodic pattern or a flat color, and view-dependent effects."""
    layer.color = rng.uniform(0, 255, size=3).astype(np.float32)
    if rng.random() >= textureless_probability:
        angle = rng.uniform(-np.pi, np.pi)
        if rng.random() < config.periodic_probability:
            # Stripes or checks at a fixed period in the image: repetitive texture that makes
            # matching ambiguous by whole periods.
            period = rng.uniform(*config.periodic_period)
            other = rng.uniform(0, 255, size=3).astype(np.float32)
            layer.pattern = (float(period), bool(rng.random() < 0.5), other)
            cos, sin = np.cos(angle), np.sin(angle)
            offset = rng.uniform(0, period, size=2)
        else:
            texture = textures[int(rng.integers(len(textures)))]
            scale = 2.0 ** rng.uniform(-1.0, 0.5)  # texture pixels per image pixel
            cos, sin = np.cos(angle) * scale, np.sin(angle) * scale
            offset = rng.uniform(0, 1, size=2) * texture.shape[1::-1]
            layer.texture = texture
        layer.texture_affine = np.array([[cos, -sin, offset[0]], [sin, cos, offset[1]]])
    if rng.random() < config.non_lambertian_probability:
        layer.right_gain = float(rng.uniform(0.8, 1.2))
        layer.highlight = np.array([
            rng.uniform(0, width), rng.uniform(0, height),
            rng.uniform(0.03, 0.2) * min(height, width), rng.uniform(40, 160),
        ])
        layer.highlight_shift = float(rng.uniform(-0.05, 0.05) * width)
    return layer


def _random_object(rng, config, kind: str, low, high) -> Layer:
    """Draw a foreground layer's geometry: thin bars, or a (sometimes curved) blob."""
    height, width = config.height, config.width
    identity = np.zeros((2, 3))
    if kind == "thin":
        params, x_range, y_range = _random_bars(rng, config, height, width)
        plane = _random_plane(rng, config, x_range, y_range, low, high)
        return Layer(plane, "bars", params, None, np.zeros(3, np.float32), identity, kind=kind)
    # A near object's centre lies where its match is still inside the right view.
    x_span = (min(high / width, 1.0), 1.0) if kind == "near" else (-0.1, 1.1)
    shape, params, x_range, y_range = _random_outline(rng, height, width, x_span)
    plane = _random_plane(rng, config, x_range, y_range, low, high)
    layer = Layer(plane, shape, params, None, np.zeros(3, np.float32), identity, kind=kind)
    if rng.random() < config.curved_probability:
        layer = _curve(rng, config, layer, x_range, y_range, low, high)
    return layer


def random_scene(rng: np.random.Generator, config: SyntheticConfig,
                 textures: Optional[Sequence[np.ndarray]] = None) -> List[Layer]:
    """Draw the layers of one scene; a random disparity span stands in for a random baseline.

    Disparities stay within max_disparity except for a near object (near_probability),
    drawn between max_disparity and near_max_disparity.
    """
    textures = load_textures() if textures is None else textures
    height, width = config.height, config.width
    span = rng.uniform(config.min_disparity_span, config.max_disparity)
    floor = rng.uniform(0.5, 0.3 * span)
    full = (-0.5, width - 0.5), (-0.5, height - 0.5)
    background = Layer(_random_plane(rng, config, *full, floor, floor + 0.3 * (span - floor)),
                       "full", np.zeros(0), None, np.zeros(3, np.float32), np.zeros((2, 3)),
                       kind="background")
    if rng.random() < config.curved_probability:
        background = _curve(rng, config, background, *full, floor, floor + 0.3 * (span - floor))
    # Only a flat scene leaves the background (and floor) untextured; small flat patches
    # come from the foreground layers.
    flat = float(rng.random() < config.flat_background_probability)
    layers = [_random_appearance(rng, config, textures, background, height, width, flat)]
    if rng.random() < config.ground_probability:
        layers.append(_random_appearance(rng, config, textures,
                                         _random_ground(rng, config, floor, span),
                                         height, width, flat))
    for _ in range(int(rng.integers(config.min_layers, config.max_layers + 1)) - 1):
        kind = "thin" if rng.random() < config.thin_probability else "object"
        layers.append(_random_appearance(rng, config, textures,
                                         _random_object(rng, config, kind, floor, span),
                                         height, width, config.textureless_probability))
    if rng.random() < config.near_probability:
        near = _random_object(rng, config, "near", config.max_disparity,
                              config.near_max_disparity)
        layers.append(_random_appearance(rng, config, textures, near, height, width,
                                         config.textureless_probability))
    return layers


def _render_view(layers, height, width, right_view: bool):
    """Z-buffer the layers into one view; returns color, disparity and visible layer index."""
    y, x = np.mgrid[0:height, 0:width].astype(np.float64)
    depth = np.full((height, width), -np.inf)
    index = np.full((height, width), -1, dtype=np.int32)
    color = np.zeros((height, width, 3), dtype=np.float32)
    for k, layer in enumerate(layers):
        x_left = layer.left_x_from_right(x, y) if right_view else x
        disparity = layer.disparity(x_left, y)
        front = layer.covers(x_left, y) & (disparity > depth)
        if not front.any():
            continue
        shade = layer.appearance(x_left, y)
        shade = shade * (layer.right_gain if right_view else 1.0)
        shade = shade + layer.highlight_term(x, y, right_view)[..., None]
        color[front] = shade[front]
        depth[front] = disparity[front]
        index[front] = k
    return color, depth, index


def render(layers: Sequence[Layer], height: int, width: int) -> SyntheticView:
    """Render both views and the left disparity with occlusion-correct visibility."""
    left, disparity, left_layer = _render_view(layers, height, width, right_view=False)
    right, _, right_layer = _render_view(layers, height, width, right_view=True)
    # A left pixel is visible on the right if it lands inside the image and no other layer
    # is nearer (larger disparity) at that right-image position.
    y = np.mgrid[0:height, 0:width][0].astype(np.float64)
    x_right = np.arange(width, dtype=np.float64)[None, :] - disparity
    non_occluded = (x_right >= 0) & (x_right <= width - 1)
    for k, layer in enumerate(layers):
        x_left = layer.left_x_from_right(x_right, y)
        nearer = layer.covers(x_left, y) & (layer.disparity(x_left, y) > disparity + 1e-6)
        non_occluded &= ~(nearer & (left_layer != k))
    return SyntheticView(
        left=np.clip(np.rint(left), 0, 255).astype(np.uint8),
        right=np.clip(np.rint(right), 0, 255).astype(np.uint8),
        disparity=disparity.astype(np.float32),
        non_occluded=non_occluded,
        left_layer=left_layer,
        right_layer=right_layer,
        layers=list(layers),
    )


class SyntheticStereoDataset:
    """Indexable, endless-in-practice dataset: item i is always the same scene for a seed.

    Determinism per (seed, index) makes DistributedSampler shards and resumed runs see exactly
    the data an uninterrupted run would.
    """

    def __init__(self, length: int = 100_000, config: SyntheticConfig = SyntheticConfig(),
                 seed: int = 0):
        """Describe `length` scenes drawn from `config` with base seed `seed`."""
        if length <= 0:
            raise ValueError(f"synthetic dataset length must be positive, got {length}")
        self.length = length
        self.config = config
        self.seed = seed

    def __len__(self) -> int:
        """Return the number of distinct scenes."""
        return self.length

    def view(self, index: int) -> SyntheticView:
        """Render scene `index` with all bookkeeping (used by tests and previews)."""
        if not 0 <= index < self.length:
            raise IndexError(f"synthetic index {index} outside [0, {self.length})")
        rng = np.random.default_rng([self.seed, index])
        layers = random_scene(rng, self.config)
        return render(layers, self.config.height, self.config.width)

    def __getitem__(self, index: int):
        """Return (left, right, disparity, valid) as numpy arrays, like the real datasets."""
        view = self.view(index)
        return view.left, view.right, view.disparity, np.isfinite(view.disparity)
