"""The stereo_node parameters: names, defaults, descriptions and ranges in one table.

config/stereo_node.yaml repeats the defaults for users to edit; a test keeps the two equal.
"""

from dataclasses import dataclass
from typing import Any, Dict, Mapping, Optional, Tuple

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

from wave_stereo_ros.pipeline.sync import DEFAULT_FUTURE_TOLERANCE_S


@dataclass(frozen=True)
class ParameterSpec:
    """One declared parameter; a range is (from, to), inclusive."""

    name: str
    default: Any
    description: str
    value_range: Optional[Tuple[float, float]] = None

    def descriptor(self) -> ParameterDescriptor:
        """Return the descriptor rclpy enforces (type from the default, range if any)."""
        descriptor = ParameterDescriptor(name=self.name, description=self.description)
        if self.value_range is not None and isinstance(self.default, int):
            descriptor.integer_range = [IntegerRange(
                from_value=int(self.value_range[0]), to_value=int(self.value_range[1]), step=1)]
        elif self.value_range is not None:
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(self.value_range[0]), to_value=float(self.value_range[1]),
                step=0.0)]
        return descriptor


PARAMETERS = (
    ParameterSpec('weights', '',
                  'Checkpoint path (.pth); empty loads the bundled default weights.'),
    ParameterSpec('device', 'auto', 'Where the network runs: auto, cpu, cuda or cuda:N.'),
    ParameterSpec('precision', 'fp32', 'Arithmetic precision: fp32, fp16 or bf16.'),
    ParameterSpec('iterations', 8, 'Refinement iterations per frame (the paper uses 8).',
                  (1, 32)),
    ParameterSpec('max_disparity', 192,
                  'Largest disparity in input pixels; above 192 the input is scaled down.',
                  (16, 1024)),
    ParameterSpec('pgcp_every', 3, 'Inject PGCP global context every K iterations; 0 = off.',
                  (0, 32)),
    ParameterSpec('upsample_mode', 'consistency_guided',
                  'Final upsampling: consistency_guided or standard.'),
    ParameterSpec('approximate_sync', False,
                  'Pair inputs whose stamps differ by less than slop instead of exactly.'),
    ParameterSpec('slop', 0.01, 'Largest stamp spread of an approximate set, in seconds.',
                  (0.0001, 1.0)),
    ParameterSpec('queue_size', 10, 'Messages kept per input while waiting for partners.',
                  (1, 100)),
    ParameterSpec('future_stamp_tolerance', DEFAULT_FUTURE_TOLERANCE_S,
                  'Inputs stamped more than this many seconds ahead of the node\'s clock are '
                  'rejected, so they cannot stall synchronisation.', (0.001, 86400.0)),
    ParameterSpec('reliable_qos', False,
                  'Subscribe reliably (needed for bag playback) instead of SensorData QoS.'),
    ParameterSpec('publish_point_cloud', True, 'Publish points2 while it has subscribers.'),
    ParameterSpec('point_cloud.use_color', True, 'Add the packed rgb field from the left image.'),
    ParameterSpec('point_cloud.min_depth', 0.0, 'Points nearer than this (m) become NaN.',
                  (0.0, 1000.0)),
    ParameterSpec('point_cloud.max_depth', 100.0, 'Points farther than this (m) become NaN.',
                  (0.0, 1000.0)),
    ParameterSpec('point_cloud.decimation', 1, 'Keep every N-th row and column in the cloud.',
                  (1, 16)),
    ParameterSpec('confidence_threshold', 0.0,
                  'Pixels whose confidence is below this are published as invalid.',
                  (0.0, 1.0)),
)
DEFAULTS: Dict[str, Any] = {spec.name: spec.default for spec in PARAMETERS}

ENGINE_CONSTRUCTION = ('weights', 'device', 'precision')
"""Changing one of these builds a new engine."""
ENGINE_SETTINGS = ('iterations', 'max_disparity', 'pgcp_every', 'upsample_mode')
"""These go to engine.configure() between frames."""
INPUT_SETTINGS = ('approximate_sync', 'slop', 'queue_size', 'future_stamp_tolerance',
                  'reliable_qos')
"""Changing one of these re-creates the subscriptions and the synchroniser."""


def cross_check(settings: Mapping[str, Any]) -> Optional[str]:
    """Return why a complete set of values is inconsistent, or None if it is fine.

    Single values are already checked by their descriptors; this covers the relations.
    """
    near, far = settings['point_cloud.min_depth'], settings['point_cloud.max_depth']
    if not near < far:
        return (f'point_cloud.min_depth ({near}) must be smaller than '
                f'point_cloud.max_depth ({far})')
    return None


def engine_arguments(settings: Mapping[str, Any]) -> Dict[str, Any]:
    """Keyword arguments for StereoEngine built from the node's settings."""
    return {name: settings[name] for name in ENGINE_CONSTRUCTION + ENGINE_SETTINGS}
