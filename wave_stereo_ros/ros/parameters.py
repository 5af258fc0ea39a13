"""The stereo_node parameters: names, defaults, descriptions and ranges in one table.

Every parameter is a setting of :mod:`wave_stereo_ros.settings`: the engine, synchronization
and output settings, which the command-line tools read too, and the node-only ones
(``settings.NODE``); this module puts them in the node's order and makes their descriptors.
config/stereo_node.yaml repeats the defaults for users to edit; a test keeps the two equal.
"""

from dataclasses import dataclass
from typing import Any, Dict, Mapping, Optional, Tuple

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

from wave_stereo_ros import settings
from wave_stereo_ros.settings import SETTINGS, Setting, choice_problem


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


PARAMETERS = tuple(ParameterSpec.of(setting) for setting in (
    *settings.ENGINE, SETTINGS['engine_failures_before_rebuild'],
    SETTINGS['warmup_width'], SETTINGS['warmup_height'],
    SETTINGS['approximate_sync'], *settings.SYNC, SETTINGS['reliable_qos'],
    SETTINGS['image_transport'],
    SETTINGS['publish_point_cloud'], SETTINGS['point_cloud.use_color'], *settings.OUTPUT))
"""Every setting once (settings.NODE's beside the group each belongs with), in the order
``ros2 param list`` and config/stereo_node.yaml show them."""
PARAMETER_DEFAULTS: Dict[str, Any] = {spec.name: spec.default for spec in PARAMETERS}

ENGINE_CONSTRUCTION = tuple(
    s.name for s in settings.ENGINE if s.name not in settings.RUNTIME_ENGINE_SETTINGS)
"""Changing one of these builds a new engine."""
ENGINE_SETTINGS = settings.RUNTIME_ENGINE_SETTINGS
"""These go to engine.configure() between frames."""
INPUT_SETTINGS = ('approximate_sync', *(s.name for s in settings.SYNC), 'reliable_qos',
                  'image_transport')
"""Changing one of these re-creates the subscriptions and the synchronizer."""


def cross_check(values: Mapping[str, Any]) -> Optional[str]:
    """Return why a complete set of values is inconsistent, or None if it is fine.

    Types and ranges are already checked by the descriptors; this covers choices and the
    relations between values.
    """
    for spec in PARAMETERS:
        problem = spec.choices and choice_problem(spec.name, spec.choices, values[spec.name])
        if problem:
            return problem
    width, height = values['warmup_width'], values['warmup_height']
    if (width == 0) != (height == 0):
        return (f'warmup_width ({width}) and warmup_height ({height}) must both be the '
                "camera's size, or both 0 for no warm-up")
    near, far = values['point_cloud.min_depth'], values['point_cloud.max_depth']
    if not near < far:
        return (f'point_cloud.min_depth ({near}) must be smaller than '
                f'point_cloud.max_depth ({far})')
    return None


def engine_arguments(values: Mapping[str, Any]) -> Dict[str, Any]:
    """Keyword arguments for StereoEngine built from the node's settings."""
    return {name: values[name] for name in ENGINE_CONSTRUCTION + ENGINE_SETTINGS}
