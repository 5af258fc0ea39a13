"""The training mixture: synthetic scenes and real datasets, drawn by weight and augmented.

Item ``i`` of an epoch is a pure function of ``(seed, i)``: which source, which pair and
every augmentation draw come from ``numpy.random.default_rng([seed, i])``. DistributedSampler
shards and a resumed run therefore see exactly what an uninterrupted run would.
"""

from dataclasses import dataclass
from typing import Callable, List, Sequence, Tuple

import cv2
import numpy as np
import torch

from ..offline.datasets import FORMATS, find_scenes
from .augment import AugmentConfig, augment
from .synthetic import SyntheticConfig, SyntheticStereoDataset

SYNTHETIC = "synthetic"


@dataclass
class Source:
    """One dataset in the mixture: ``get(index) -> (left, right, disparity, valid)``."""

    name: str
    length: int
    get: Callable[[int], Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]
    weight: float


def parse_source_spec(spec: str) -> Tuple[str, str, float]:
    """Split ``synthetic[:WEIGHT]`` or ``FORMAT:PATH[:WEIGHT]`` into (format, path, weight)."""
    parts = spec.split(":")
    weight = 1.0
    if len(parts) > 1:
        try:
            weight = float(parts[-1])
            parts = parts[:-1]
        except ValueError:
            pass
    name, path = parts[0], ":".join(parts[1:])
    if name not in (SYNTHETIC,) + FORMATS:
        raise ValueError(f"dataset {spec!r}: unknown format {name!r}; use {SYNTHETIC}[:WEIGHT] "
                         f"or FORMAT:PATH[:WEIGHT] with FORMAT one of {', '.join(FORMATS)}")
    if name != SYNTHETIC and not path:
        raise ValueError(f"dataset {spec!r}: {name} needs a folder, e.g. {name}:/data/{name}")
    if not weight > 0:
        raise ValueError(f"dataset {spec!r}: weight must be > 0, got {weight}")
    return name, path, weight


# Largest synthetic disparity as a fraction of the scene width. Public stereo sets (SceneFlow,
# KITTI, Middlebury) rarely exceed a quarter of the width; beyond it most of a small crop's
# pixels leave the right view and teach nothing about matching. The occasional near object
# may reach NEAR_DISPARITY_FRACTION, which leaves part of it in both views.
MAX_DISPARITY_FRACTION = 0.25
NEAR_DISPARITY_FRACTION = 0.6


def synthetic_config_for(crop_size: Sequence[int], margin: float = 1.25) -> SyntheticConfig:
    """Render scenes a little larger than the crop so scale augmentation has room."""
    height, width = (int(np.ceil(side * margin)) for side in crop_size)
    near = min(SyntheticConfig.near_max_disparity, NEAR_DISPARITY_FRACTION * width)
    return SyntheticConfig(height=height, width=width,
                           max_disparity=float(min(160.0, MAX_DISPARITY_FRACTION * width)),
                           near_max_disparity=float(near))


def build_source(spec: str, crop_size: Sequence[int], seed: int,
                 synthetic_scenes: int = 1_000_000) -> Source:
    """Open one dataset spec; real formats go through the offline readers (lazy loading)."""
    name, path, weight = parse_source_spec(spec)
    if name == SYNTHETIC:
        scenes = SyntheticStereoDataset(synthetic_scenes, synthetic_config_for(crop_size), seed)
        return Source(SYNTHETIC, len(scenes), scenes.__getitem__, weight)
    found = find_scenes(name, path)

    def load(index: int):
        sample = found[index].load()
        if sample.disparity is None:
            raise ValueError(f"{name} scene {sample.name} has no ground truth; train only on "
                             "splits with disparity (not test splits)")
        return sample.left_rgb, sample.right_rgb, sample.disparity, sample.valid

    return Source(f"{name}:{path}", len(found), load, weight)


class TrainingMixture(torch.utils.data.Dataset):
    """Weighted mixture of sources with augmentation; items are uint8/float tensors."""

    def __init__(self, sources: List[Source], augment_config: AugmentConfig, length: int,
                 seed: int = 0):
        """Mix ``sources`` (by their weights) into an epoch of ``length`` augmented items."""
        if not sources:
            raise ValueError("the training mixture needs at least one dataset")
        self.sources = sources
        self.augment_config = augment_config
        self.length = length
        self.seed = seed
        weights = np.array([s.weight for s in sources], dtype=np.float64)
        self.probabilities = weights / weights.sum()

    def __len__(self) -> int:
        """Return the number of items in one epoch."""
        return self.length

    def __getitem__(self, index: int):
        """Draw source, pair and augmentation from the item's own generator."""
        cv2.setNumThreads(1)  # workers share the CPU with the training step
        rng = np.random.default_rng([self.seed, index])
        source = self.sources[int(rng.choice(len(self.sources), p=self.probabilities))]
        left, right, disparity, valid = source.get(int(rng.integers(source.length)))
        left, right, disparity, valid = augment(left, right, disparity, valid,
                                                self.augment_config, rng)
        return {
            "left": torch.from_numpy(left).permute(2, 0, 1),
            "right": torch.from_numpy(right).permute(2, 0, 1),
            "disparity": torch.from_numpy(disparity)[None],
            "valid": torch.from_numpy(valid)[None],
        }


def synthetic_batch(crop_size: Sequence[int], size: int, seed: int = 0) -> dict:
    """One collated batch of augmented synthetic pairs: a training step without a loader.

    Step timing and the training tests take it, so they see the batches that training sees.
    """
    mixture = TrainingMixture([build_source("synthetic", crop_size, seed)],
                              AugmentConfig(crop_size=tuple(crop_size)), size, seed)
    return torch.utils.data.default_collate([mixture[i] for i in range(size)])
