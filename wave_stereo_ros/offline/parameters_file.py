"""``--params-file``: the offline tools read the node's ROS 2 parameter files.

So that ``config/realtime.yaml`` (or a robot's own file) gives ``evaluate``, ``replay_bag``
and the benchmarks the settings the node runs with, without repeating them as flags. A file
applies as ``ros2 run ... --params-file`` applies it to stereo_node: the ``/**`` section and
any section named for the node; nested names are joined with dots (``point_cloud.max_depth``).
Flags given on the command line win over the file.
"""

import argparse
from pathlib import Path
from typing import Any, Dict, Sequence

import yaml

from ..settings import ENGINE, NAMESPACE, NODE_NAME, SETTINGS, check

NODE_SECTIONS = ("/**", NODE_NAME, f"/**/{NODE_NAME}", f"{NAMESPACE}/{NODE_NAME}")
"""Top-level keys of a parameter file that reach stereo_node under its usual name."""


class ParametersFileError(ValueError):
    """A parameter file that cannot be read, or holds a value stereo_node would refuse."""


def flatten(tree: Dict[str, Any], prefix: str = "") -> Dict[str, Any]:
    """Join nested parameter names with dots, as rcl does: ``point_cloud.max_depth``."""
    flat = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            flat.update(flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def read_parameters_file(path) -> Dict[str, Any]:
    """Return the stereo_node parameters ``path`` sets, checked as the node checks them."""
    path = Path(path)
    try:
        document = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as error:
        raise ParametersFileError(f"cannot read parameter file {path}: {error}") from None
    values: Dict[str, Any] = {}
    for section in NODE_SECTIONS:
        entry = (document or {}).get(section) if isinstance(document, dict) else None
        if isinstance(entry, dict) and isinstance(entry.get("ros__parameters"), dict):
            values.update(flatten(entry["ros__parameters"]))
    if not values:
        raise ParametersFileError(
            f"parameter file {path} has no ros__parameters for stereo_node (expected a "
            f"section named one of {', '.join(NODE_SECTIONS)})")
    unknown = sorted(set(values) - set(SETTINGS))
    if unknown:
        raise ParametersFileError(f"parameter file {path} sets {', '.join(unknown)}, which "
                                  "stereo_node does not have; remove or correct them")
    for name, value in values.items():
        expected = type(SETTINGS[name].default)
        if expected is float and type(value) is int:
            value = values[name] = float(value)
        if type(value) is not expected:
            raise ParametersFileError(f"parameter file {path}: {name} must be a "
                                      f"{expected.__name__}, got {value!r}")
        try:
            check(name, value, f"{name} in {path}")
        except ValueError as error:
            raise ParametersFileError(str(error)) from None
    return values


def engine_settings(path, skip: Sequence[str] = ()) -> Dict[str, Any]:
    """Return the engine settings (StereoEngine's arguments) that ``path`` sets, but ``skip``."""
    names = {setting.name for setting in ENGINE} - set(skip)
    return {name: value for name, value in read_parameters_file(path).items() if name in names}


def add_parameters_file_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--params-file`` (see :func:`parse_with_parameters_file`)."""
    parser.add_argument("--params-file", type=Path, default=None,
                        help="a stereo_node parameter file (e.g. config/realtime.yaml): its "
                             "values become these flags' defaults; flags given here win")


def parse_with_parameters_file(parser: argparse.ArgumentParser,
                               argv: Sequence[str] = None) -> argparse.Namespace:
    """Parse ``argv``, taking the defaults of the settings' flags from ``--params-file``.

    Settings that this tool has no flag for (the node's QoS, say) are left out. What was
    taken is printed, so that a run says where its settings came from.
    """
    first, _ = parser.parse_known_args(argv)
    if first.params_file is not None:
        try:
            values = read_parameters_file(first.params_file)
        except ParametersFileError as error:
            parser.error(str(error))
        taken = {}
        for name, value in values.items():
            current = parser.get_default(SETTINGS[name].dest)
            if current is None:
                continue
            taken[SETTINGS[name].dest] = [value] if isinstance(current, list) else value
        parser.set_defaults(**taken)
        listed = ", ".join(f"{dest}={value}" for dest, value in taken.items())
        print(f"{parser.prog}: from {first.params_file}: {listed or 'nothing this tool uses'}",
              flush=True)
    return parser.parse_args(argv)
