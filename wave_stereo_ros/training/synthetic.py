"""Procedural stereo pairs with exact disparity, so training needs no download.

A scene is a stack of planar layers (a background plane plus random ellipses and convex
polygons), each textured with a photograph that scikit-image ships. A 3-D plane projects to a
disparity that is affine in the image, d(x, y) = a·x + b·y + c, so both views can be rendered
analytically: the right view inverts x_r = x_l − d(x_l, y) in closed form, and a z-buffer on
disparity (larger is nearer) resolves occlusions in each view. The Middlebury Motorcycle pair
that scikit-image also ships is the project's held-out check and is never used here.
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
    """Ranges the random scenes are drawn from (disparities in pixels of the output size)."""

    height: int = 192
    width: int = 384
    min_layers: int = 2
    max_layers: int = 12
    min_disparity_span: float = 8.0
    max_disparity: float = 128.0
    max_slant: float = 0.2
    textureless_probability: float = 0.1
    non_lambertian_probability: float = 0.25

    def __post_init__(self):
        """Reject ranges that cannot produce a valid scene."""
        if self.height < 8 or self.width < 8:
            raise ValueError(f"synthetic size {self.height}x{self.width} is too small (>= 8x8)")
        if not 0 < self.min_disparity_span <= self.max_disparity:
            raise ValueError("need 0 < min_disparity_span <= max_disparity")
        if not 0 <= self.max_slant < 0.5:
            raise ValueError("max_slant must be in [0, 0.5) so the right view stays one-to-one")
        if not 1 <= self.min_layers <= self.max_layers:
            raise ValueError("need 1 <= min_layers <= max_layers")


@dataclass
class Layer:
    """One planar surface: disparity plane, outline in left-image coordinates, appearance."""

    plane: Tuple[float, float, float]  # (a, b, c): d = a*x + b*y + c
    shape: str  # "full", "ellipse" or "polygon"
    shape_params: np.ndarray
    texture: Optional[np.ndarray]  # None means textureless (flat colour)
    colour: np.ndarray
    texture_affine: np.ndarray  # 2x3: left-image (x, y, 1) -> texture (u, v)
    right_gain: float = 1.0  # view-dependent brightness of the right view
    highlight: Optional[np.ndarray] = None  # (x, y, radius, strength) in image coordinates
    highlight_shift: float = 0.0  # extra right-view shift that does not follow the surface

    def disparity(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Evaluate the layer's disparity plane at left-image coordinates."""
        a, b, c = self.plane
        return a * x + b * y + c

    def left_x_from_right(self, x_right: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Invert x_r = x_l − d(x_l, y) for this plane, exactly."""
        a, b, c = self.plane
        return (x_right + b * y + c) / (1.0 - a)

    def covers(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether left-image points (x, y) lie on this layer's outline."""
        if self.shape == "full":
            return np.ones(np.broadcast(x, y).shape, dtype=bool)
        if self.shape == "ellipse":
            cx, cy, rx, ry, angle = self.shape_params
            cos, sin = np.cos(angle), np.sin(angle)
            u = (x - cx) * cos + (y - cy) * sin
            v = -(x - cx) * sin + (y - cy) * cos
            return (u / rx) ** 2 + (v / ry) ** 2 <= 1.0
        # Convex polygon, counter-clockwise in (x, y): inside when left of every edge.
        vertices = self.shape_params
        inside = np.ones(np.broadcast(x, y).shape, dtype=bool)
        for (x0, y0), (x1, y1) in zip(vertices, np.roll(vertices, -1, axis=0)):
            inside &= (x1 - x0) * (y - y0) - (y1 - y0) * (x - x0) >= 0.0
        return inside

    def appearance(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Surface colour at left-image coordinates (the texture is glued to the surface)."""
        if self.texture is None:
            return np.broadcast_to(self.colour, x.shape + (3,)).astype(np.float32)
        m = self.texture_affine
        u = (m[0, 0] * x + m[0, 1] * y + m[0, 2]).astype(np.float32)
        v = (m[1, 0] * x + m[1, 1] * y + m[1, 2]).astype(np.float32)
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


def _random_outline(rng, height, width) -> Tuple[str, np.ndarray, Tuple, Tuple]:
    """Draw an ellipse or convex polygon and the bounding box its plane must respect."""
    cx, cy = rng.uniform(-0.1, 1.1) * width, rng.uniform(-0.1, 1.1) * height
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


def _random_appearance(rng, config, textures, layer: Layer, height, width,
                       textureless_probability: float) -> Layer:
    """Attach a texture (or flat colour) and optional view-dependent effects to a layer."""
    layer.colour = rng.uniform(0, 255, size=3).astype(np.float32)
    if rng.random() >= textureless_probability:
        texture = textures[int(rng.integers(len(textures)))]
        scale = 2.0 ** rng.uniform(-1.0, 0.5)  # texture pixels per image pixel
        angle = rng.uniform(-np.pi, np.pi)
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


def random_scene(rng: np.random.Generator, config: SyntheticConfig,
                 textures: Optional[Sequence[np.ndarray]] = None) -> List[Layer]:
    """Draw the layers of one scene; a random disparity span stands in for a random baseline."""
    textures = load_textures() if textures is None else textures
    height, width = config.height, config.width
    span = rng.uniform(config.min_disparity_span, config.max_disparity)
    floor = rng.uniform(0.5, 0.3 * span)
    full = (-0.5, width - 0.5), (-0.5, height - 0.5)
    identity = np.zeros((2, 3))
    background = Layer(_random_plane(rng, config, *full, floor, floor + 0.3 * (span - floor)),
                       "full", np.zeros(0), None, np.zeros(3, np.float32), identity)
    # The background is always textured: flat patches come from the foreground layers.
    layers = [_random_appearance(rng, config, textures, background, height, width, 0.0)]
    for _ in range(int(rng.integers(config.min_layers, config.max_layers + 1)) - 1):
        shape, params, x_range, y_range = _random_outline(rng, height, width)
        plane = _random_plane(rng, config, x_range, y_range, floor, span)
        layer = Layer(plane, shape, params, None, np.zeros(3, np.float32), identity)
        layers.append(_random_appearance(rng, config, textures, layer, height, width,
                                         config.textureless_probability))
    return layers


def _render_view(layers, height, width, right_view: bool):
    """Z-buffer the layers into one view; returns colour, disparity and visible layer index."""
    y, x = np.mgrid[0:height, 0:width].astype(np.float64)
    depth = np.full((height, width), -np.inf)
    index = np.full((height, width), -1, dtype=np.int32)
    colour = np.zeros((height, width, 3), dtype=np.float32)
    for k, layer in enumerate(layers):
        x_left = layer.left_x_from_right(x, y) if right_view else x
        disparity = layer.disparity(x_left, y)
        front = layer.covers(x_left, y) & (disparity > depth)
        if not front.any():
            continue
        shade = layer.appearance(x_left, y)
        shade = shade * (layer.right_gain if right_view else 1.0)
        shade = shade + layer.highlight_term(x, y, right_view)[..., None]
        colour[front] = shade[front]
        depth[front] = disparity[front]
        index[front] = k
    return colour, depth, index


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
