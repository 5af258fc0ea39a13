"""The stereo_node parameters: names, defaults, descriptions and ranges in one table.

The engine, synchronisation and output settings come from :mod:`wave_stereo_ros.settings`,
which the command-line tools read too; the parameters only the node has are declared here.
config/stereo_node.yaml repeats the defaults for users to edit; a test keeps the two equal.
"""

from dataclasses import dataclass
from typing import Any, Dict, Mapping, Optional, Tuple

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

from wave_stereo_ros import settings
from wave_stereo_ros.settings import Setting, choice_problem

from .stereo_inputs import IMAGE_TRANSPORTS


@dataclass(frozen=True)
class ParameterSpec:
    """One declared parameter; a range is (from, to), inclusive."""

    name: str
    default: Any
    description: str
    value_range: Optional[Tuple[float, float]] = None
    choices: Tuple[str, ...] = ()

    @classmethod
    def of(cls, setting: Setting) -> 'ParameterSpec':
        """Declare a shared setting as a parameter."""
        return cls(setting.name, setting.default, setting.help, setting.limits, setting.choices)

    def descriptor(self) -> ParameterDescriptor:
        """Return the descriptor rclpy enforces (type from the default, range if any).

        ROS has no enumerated parameters, so choices are named in additional_constraints
        and checked by :func:`cross_check`.
        """
        descriptor = ParameterDescriptor(name=self.name, description=self.description)
        if self.value_range is not None and isinstance(self.default, int):
            descriptor.integer_range = [IntegerRange(
                from_value=int(self.value_range[0]), to_value=int(self.value_range[1]), step=1)]
        elif self.value_range is not None:
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(self.value_range[0]), to_value=float(self.value_range[1]),
                step=0.0)]
        if self.choices:
            descriptor.additional_constraints = f'one of: {", ".join(self.choices)}'
        return descriptor


PARAMETERS = (
    ParameterSpec('weights', '',
                  'Checkpoint path (.pth), or a bundled set by name: default (also empty) or '
                  'compact (the CPU-sized variant).'),
    *(ParameterSpec.of(setting) for setting in settings.ENGINE),
    ParameterSpec('engine_failures_before_rebuild', 3,
                  'Failed inferences in a row after which /diagnostics reports ERROR and the '
                  'engine is rebuilt with the same settings.', (1, 1000)),
    ParameterSpec('approximate_sync', False,
                  'Pair inputs whose stamps differ by less than slop instead of exactly.'),
    *(ParameterSpec.of(setting) for setting in settings.SYNC),
    ParameterSpec('reliable_qos', False,
                  'Subscribe reliably (needed for bag playback) instead of SensorData QoS.'),
    ParameterSpec('image_transport', 'raw', 'Subscribe to raw images, or to <image topic>'
                  '/compressed (jpeg/png from image_transport\'s compressed plugin).',
                  choices=IMAGE_TRANSPORTS),
    ParameterSpec('publish_point_cloud', True, 'Publish points2 while it has subscribers.'),
    ParameterSpec('point_cloud.use_color', True, 'Add the packed rgb field from the left image.'),
    *(ParameterSpec.of(setting) for setting in settings.OUTPUT),
)
DEFAULTS: Dict[str, Any] = {spec.name: spec.default for spec in PARAMETERS}

ENGINE_CONSTRUCTION = ('weights',) + tuple(
    s.name for s in settings.ENGINE if s.name not in settings.RUNTIME_ENGINE_SETTINGS)
"""Changing one of these builds a new engine."""
ENGINE_SETTINGS = settings.RUNTIME_ENGINE_SETTINGS
"""These go to engine.configure() between frames."""
INPUT_SETTINGS = ('approximate_sync', *(s.name for s in settings.SYNC), 'reliable_qos',
                  'image_transport')
"""Changing one of these re-creates the subscriptions and the synchroniser."""


def cross_check(values: Mapping[str, Any]) -> Optional[str]:
    """Return why a complete set of values is inconsistent, or None if it is fine.

    Types and ranges are already checked by the descriptors; this covers choices and the
    relations between values.
    """
    for spec in PARAMETERS:
        problem = spec.choices and choice_problem(spec.name, spec.choices, values[spec.name])
        if problem:
            return problem
    near, far = values['point_cloud.min_depth'], values['point_cloud.max_depth']
    if not near < far:
        return (f'point_cloud.min_depth ({near}) must be smaller than '
                f'point_cloud.max_depth ({far})')
    return None


def engine_arguments(values: Mapping[str, Any]) -> Dict[str, Any]:
    """Keyword arguments for StereoEngine built from the node's settings."""
    return {name: values[name] for name in ENGINE_CONSTRUCTION + ENGINE_SETTINGS}
