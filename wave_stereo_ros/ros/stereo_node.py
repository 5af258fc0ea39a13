"""stereo_node: synchronized rectified stereo in, disparity, depth and PointCloud2 out.

Threads:

- the executor (rclpy's events executor where it has one, ros/executor.py), spun by the
  main thread, runs every callback: the subscriptions, the synchronizer's hand-off, the
  diagnostics timer and the parameter callbacks. The hand-off only puts the newest complete
  set into a one-item slot; a set still waiting there when a newer one arrives is dropped
  and counted, so latency stays bounded at any input rate;
- the inference thread (``stereo_inference``) takes the set from the slot, decodes it and
  runs the engine, then hands the result over through a one-frame queue, so it waits for
  the output thread rather than pile results up;
- the output thread (``stereo_outputs``) builds and publishes frame N's messages while
  frame N+1 is inferred. A helper (``stereo_geometry``, a one-thread pool) builds every
  other row band of the disparity, depth, color and confidence planes beside it, then
  builds and publishes the point cloud while the output thread publishes the images;
- an engine builder (``stereo_engine_builder``), started by a parameter change or by the
  inference thread after repeated failures, builds a new engine while the old one serves.

Messages are built by wave_stereo_ros.pipeline (shared with the offline tools) and published
as CDR through rcl (serialized_publish), without rclpy's copy and with the interpreter lock
released.

Parameters never wait for a frame: run-time engine settings are handed to
``engine.configure``, which takes effect from the next frame; changing what the engine is
built from (weights, device, precision, backend, backend_device) builds the new engine on
the builder thread while the old one keeps serving, and a failed build is logged, reported
on /diagnostics and undone (the parameters return to the serving engine's values). An
engine that fails ``engine_failures_before_rebuild`` frames in a row puts /diagnostics at
ERROR and is rebuilt in the same way, with the same parameters, until frames succeed again.

Robustness: every callback the node owns (subscriptions, the synchronizer hand-off, the
diagnostics timer, the parameter callback) runs through a CallbackGuard, so no message or
bug ends the node; bad input is refused with a reason whose kind throttles the log and is
counted on /diagnostics.
"""

import argparse
import queue
import signal
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable, Dict, Optional

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from stereo_msgs.msg import DisparityImage

from wave_stereo_ros.msg import StereoInferenceInfo
from wave_stereo_ros.pipeline import outputs
from wave_stereo_ros.pipeline.errors import INFERENCE, OUTPUT, InputError
from wave_stereo_ros.pipeline.process_tuning import (
    freeze_startup_objects,
    tune_for_frame_pipeline,
)
from wave_stereo_ros.pipeline.stereo_set import (
    OutputSettings,
    decode_stereo_set,
    emit_frame_outputs,
)
from wave_stereo_ros.pipeline.typestore import (
    CAMERA_INFO,
    DISPARITY_IMAGE,
    IMAGE,
    INFERENCE_INFO,
    POINT_CLOUD2,
    prepare_codecs,
    serialized_view,
)
from wave_stereo_ros.settings import BACKENDS, NODE_NAME, TOPICS

from .callback_guard import CallbackGuard
from .dds_profile import (
    PROFILE_VARIABLE,
    PUBLICATION_MODE_VARIABLE,
    use_asynchronous_publication,
    use_large_data_profile,
)
from .executor import create_executor, spin_until_shutdown
from .frame_stats import FrameStats
from .latest_slot import LatestSlot
from .package_logging import forward_package_logs, stop_forwarding
from .parameters import (
    ENGINE_CONSTRUCTION,
    ENGINE_SETTINGS,
    INPUT_SETTINGS,
    PARAMETERS,
    cross_check,
    engine_arguments,
)
from .serialized_publish import serialized_publisher
from .stereo_inputs import INPUTS, RAW_TAKEN, StereoInputs

ERROR_LOG_PERIOD_S = 5.0
"""One kind of skip reason is logged at most once per period; diagnostics count every skip."""
RECENT_ERROR_S = 10.0
"""Diagnostics report WARN while the last skipped frame is younger than this."""
DIAGNOSTICS_PERIOD_S = 1.0
WORKER_JOIN_TIMEOUT_S = 10.0


def build_engine(**arguments):
    """Construct the real StereoEngine.

    Imported here so that torch loads only when a real engine is wanted: start-up errors in
    parameters surface at once, and nodes built with another factory never pay for it.
    """
    from wave_stereo_ros.inference import StereoEngine

    return StereoEngine(**arguments)


def describe_engine(engine) -> str:
    """Name where the engine runs and in which precision, and why auto chose them."""
    choice = getattr(engine, 'runtime_choice', '')
    return f'on {engine.device} ({engine.precision})' + (f' [{choice}]' if choice else '')


class StereoNode(Node):
    """The stereo_node ROS 2 node; `engine_factory(**engine_arguments)` builds the engine."""

    def __init__(self, engine_factory: Callable[..., Any] = build_engine, **node_options):
        """Declare parameters, build the engine, then start publishers, inputs and worker.

        Raises (for main() to report) when a parameter is inconsistent or the engine cannot
        be built, e.g. a missing weights file or an unavailable device.
        """
        super().__init__(NODE_NAME, **node_options)
        for spec in PARAMETERS:
            self.declare_parameter(spec.name, spec.default, spec.descriptor())
        settings = {spec.name: self.get_parameter(spec.name).value for spec in PARAMETERS}
        problem = cross_check(settings)
        if problem is not None:
            raise ValueError(problem)
        self._settings: Dict[str, Any] = settings
        self._engine_factory = engine_factory
        self._log_forwarding = forward_package_logs(self.get_logger())
        try:
            self._engine = engine_factory(**engine_arguments(settings))
        except Exception:
            stop_forwarding(self._log_forwarding)
            raise
        self._serving = {name: settings[name] for name in ENGINE_CONSTRUCTION}
        self._target = self._serving  # what the serving engine, or the one being built, is
        self._builder: Optional[threading.Thread] = None
        self._build_lock = threading.Lock()  # the executor and the inference thread start builds
        self.engine_state = 'ready'
        self._engine_failures = 0  # inferences failed in a row; only the inference thread writes
        self._failures_toward_rebuild = 0  # of those, since a build last started or ran
        self._engine_rebuilds = 0
        self._engine_error = ''
        self._slot = LatestSlot()
        self._geometry_pool = ThreadPoolExecutor(max_workers=1,
                                                 thread_name_prefix='stereo_geometry')
        self._inferred: 'queue.Queue[Optional[tuple]]' = queue.Queue(maxsize=1)
        self._stats = FrameStats()
        self._guard = CallbackGuard(self.get_logger())
        self._last_logged: Dict[str, float] = {}
        self._unlogged: Dict[str, int] = {}
        self._log_lock = threading.Lock()  # the worker and the executor both report

        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self._disparity_pub = self.create_publisher(DisparityImage, TOPICS.disparity, reliable)
        self._depth_pub = self.create_publisher(Image, TOPICS.depth, reliable)
        self._depth_info_pub = self.create_publisher(CameraInfo, TOPICS.depth_info, reliable)
        self._cloud_pub = self.create_publisher(PointCloud2, TOPICS.points, reliable)
        self._color_pub = self.create_publisher(Image, TOPICS.disparity_color, reliable)
        self._confidence_pub = self.create_publisher(Image, TOPICS.confidence, reliable)
        self._info_pub = self.create_publisher(StereoInferenceInfo,
                                               f'~/{TOPICS.inference_info}', reliable)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', reliable)
        self._publish_serialized = {
            name: serialized_publisher(publisher) for name, publisher in zip(TOPICS.outputs, (
                self._disparity_pub, self._depth_pub, self._depth_info_pub, self._cloud_pub,
                self._color_pub, self._confidence_pub, self._info_pub))}
        # The outputs' types, as serialised by the pipeline, and the raw-taken inputs'.
        prepare_codecs({DISPARITY_IMAGE, IMAGE, CAMERA_INFO, POINT_CLOUD2, INFERENCE_INFO,
                        *RAW_TAKEN.values()})

        self._inputs = self._subscribe(settings)
        self.add_on_set_parameters_callback(self._guard.wrap(
            'parameter callback', self._on_set_parameters,
            lambda error: SetParametersResult(
                successful=False, reason=f'internal error ({type(error).__name__}: {error})')))
        self.add_post_set_parameters_callback(self._guard.wrap(
            'post-set parameter callback', self._start_build))
        self.create_timer(DIAGNOSTICS_PERIOD_S,
                          self._guard.wrap('diagnostics timer', self._publish_diagnostics))
        self._workers = [threading.Thread(target=self._infer_frames, name='stereo_inference',
                                          daemon=True),
                         threading.Thread(target=self._publish_frames, name='stereo_outputs',
                                          daemon=True)]
        for worker in self._workers:
            worker.start()
        self.get_logger().info(
            f'ready: engine {describe_engine(self._engine)}, '
            f'{"approximate" if settings["approximate_sync"] else "exact"} sync via '
            f'{self._inputs.implementation}')

    @property
    def dropped_frames(self) -> int:
        """Complete sets replaced by a newer one before the worker could take them."""
        return self._slot.dropped

    @property
    def processed_frames(self) -> int:
        """Complete sets whose outputs were all published (processed_frames on /diagnostics)."""
        return self._stats.processed

    @property
    def skipped_frames(self) -> int:
        """Complete sets that gave no outputs: bad input, a failed inference (skipped_frames)."""
        return self._stats.skipped

    def destroy_node(self):
        """Stop the workers before the publishers they use disappear."""
        stop_forwarding(self._log_forwarding)
        self._slot.close()
        for worker in self._workers:
            worker.join(WORKER_JOIN_TIMEOUT_S)
        self._geometry_pool.shutdown()
        super().destroy_node()

    # Inputs -----------------------------------------------------------------------------

    def _subscribe(self, settings: Dict[str, Any]) -> StereoInputs:
        return StereoInputs(
            self, self._guard.wrap('synchronizer hand-off', self._hand_off),
            lambda error: self._report(error.kind, str(error), self._stats.record_rejection,
                                       'rejecting message'),
            self._guard, approximate=settings['approximate_sync'], slop=settings['slop'],
            queue_size=settings['queue_size'], reliable=settings['reliable_qos'],
            future_tolerance=settings['future_stamp_tolerance'],
            transport=settings['image_transport'])

    def _hand_off(self, left_image, right_image, left_info, right_info):
        """Pass the set to the worker; this runs under the synchronizer's lock."""
        self._slot.put((time.monotonic(), left_image, right_image, left_info, right_info))

    # Parameters -------------------------------------------------------------------------

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        """Apply a change only if it is consistent and the engine accepts it; never block."""
        changed = {parameter.name: parameter.value for parameter in parameters}
        candidate = {**self._settings, **changed}
        problem = cross_check(candidate)
        if problem is not None:
            return SetParametersResult(successful=False, reason=problem)
        with self._build_lock:
            try:
                builder = self._apply_to_engine(changed, candidate)
            except Exception as error:  # any engine refusal becomes the rejection's reason
                return SetParametersResult(successful=False,
                                           reason=f'{type(error).__name__}: {error}')
            if builder is not None:
                self._builder = builder  # started once rclpy has stored the values
        self._settings = candidate
        if any(name in changed for name in INPUT_SETTINGS):
            self._inputs.destroy()
            self._inputs = self._subscribe(candidate)
        return SetParametersResult(successful=True)

    def _apply_to_engine(self, changed: Dict[str, Any],
                         candidate: Dict[str, Any]) -> Optional[threading.Thread]:
        """Configure the serving engine; return a builder thread if a new engine is needed.

        configure() only swaps the engine's settings, so it needs no lock against a running
        inference: the frame in flight keeps the settings it started with.
        """
        construction = {name: candidate[name] for name in ENGINE_CONSTRUCTION}
        rebuild = construction != self._target
        if rebuild and self._building():
            raise RuntimeError(
                f'an engine is still being built ({self.engine_state}); set '
                f'{"/".join(ENGINE_CONSTRUCTION)} again once /diagnostics shows engine_state '
                '"ready"')
        settings = {name: candidate[name] for name in ENGINE_SETTINGS if name in changed}
        if settings:
            self._engine.configure(**settings)
        if not rebuild:
            return None
        self._target = construction
        self.engine_state = f'building an engine for {construction}'
        return self._builder_thread(candidate)

    def _builder_thread(self, settings: Dict[str, Any]) -> threading.Thread:
        """Prepare (not start) the thread that builds an engine from ``settings``."""
        return threading.Thread(target=self._build_engine, args=(engine_arguments(settings),),
                                name='stereo_engine_builder', daemon=True)

    def _building(self) -> bool:
        """Say whether an engine build is prepared or running (under _build_lock to act on it)."""
        builder = self._builder
        return builder is not None and (builder.ident is None or builder.is_alive())

    def _start_build(self, parameters) -> None:
        """Start a prepared engine build, now that rclpy holds the new parameter values.

        Starting it earlier would let a build that fails at once set the values back before
        rclpy stores them, leaving the parameters and the engine out of step.
        """
        builder = self._builder
        if builder is not None and builder.ident is None:
            builder.start()

    def _build_engine(self, arguments: Dict[str, Any]) -> None:
        """Build and swap in a new engine; on failure keep the old one and undo the change."""
        serving = dict(self._serving)
        try:
            engine = self._engine_factory(**arguments)
            # Run-time settings changed while it was being built apply to it too.
            engine.configure(**{name: self._settings[name] for name in ENGINE_SETTINGS})
            self._warm_up(engine)
        except Exception as error:  # a bad weights file, an unavailable device, ...
            restore = [Parameter(name, value=value) for name, value in serving.items()
                       if self._settings[name] != value]
            self.engine_state = (f'the last engine build failed ({type(error).__name__}: '
                                 f'{error}); serving the previous engine')
            self.get_logger().error(
                f'cannot build the engine for {arguments}: {type(error).__name__}: {error}; '
                'the previous engine keeps serving' + (
                    f' and {", ".join(p.name for p in restore)} are set back' if restore else ''))
            self._target = serving
            if restore:
                self.set_parameters(restore)
            return
        self._engine = engine  # the next frame takes it; the old one goes with the last
        self._serving = {name: arguments[name] for name in ENGINE_CONSTRUCTION}
        self.engine_state = 'ready'
        self.get_logger().info(f'engine rebuilt: {describe_engine(engine)}')

    def _warm_up(self, engine) -> None:
        """Run one blank pair at warmup_width x warmup_height, if set, before real frames.

        The first frame of a size exports and compiles the network (seconds on OpenVINO and
        ONNX Runtime), which a camera frame should not wait for. Raises RuntimeError naming
        the size when that inference fails.
        """
        width, height = self._settings['warmup_width'], self._settings['warmup_height']
        if not width:
            return
        self.get_logger().info(
            f'warming up at {width}x{height} (warmup_width, warmup_height): the first pair of a '
            'size exports and compiles the network, which takes seconds once')
        blank = np.zeros((height, width, 3), np.uint8)
        started = time.perf_counter()
        try:
            engine.infer(blank, blank, color_order='rgb')
        except Exception as error:
            raise RuntimeError(f'the warm-up at {width}x{height} failed '
                               f'({type(error).__name__}: {error})') from error
        self.get_logger().info(
            f'warmed up at {width}x{height} in {time.perf_counter() - started:.1f} s')

    # Workers ----------------------------------------------------------------------------

    def _infer_frames(self):
        """Inference thread: decode and infer each set, hand the result to the output thread.

        It warms the start-up engine first; sets that arrive meanwhile wait in the slot (the
        newest one) and are counted as dropped.
        """
        try:
            self._warm_up(self._engine)
        except Exception as error:  # the first frame of that size tries again
            self.get_logger().warning(f'{error}; the first frame of that size builds it instead')
        while (item := self._slot.take()) is not None:
            try:
                inferred = self._infer(*item)
            except Exception as error:  # whatever breaks one frame must not end the thread
                self._skip(OUTPUT, f'preparing the frame failed ({type(error).__name__}): {error}')
                continue
            if inferred is not None:
                self._inferred.put(inferred)
        self._inferred.put(None)

    def _infer(self, arrived, left_image, right_image, left_info, right_info):
        started = time.perf_counter()
        try:
            left, right, camera = decode_stereo_set(left_image, right_image, left_info,
                                                    right_info)
        except InputError as error:
            self._skip(error.kind, str(error))
            return None
        decode_ms = (time.perf_counter() - started) * 1e3
        try:
            result = self._engine.infer(left, right, color_order='rgb')
        except Exception as error:  # engine failures (CUDA OOM too) skip the frame only
            reason = f'inference failed ({type(error).__name__}): {error}'
            self._count_engine_failure(reason)  # decides on a rebuild before the skip counts
            self._skip(INFERENCE, reason)
            return None
        self._engine_failures = self._failures_toward_rebuild = 0
        if result.disparity.shape != left.shape[:2]:
            self._skip(OUTPUT, f'engine returned a {result.disparity.shape} disparity for a '
                               f'{left.shape[:2]} image; its results must be at the input '
                               'resolution')
            return None
        return arrived, started, decode_ms, left_image.header, left_info, left, camera, result

    def _count_engine_failure(self, reason: str) -> None:
        """Count a failed inference; rebuild the engine after enough of them in a row.

        A device that lost its context or memory, or a runtime left in a bad state, often
        recovers with a fresh engine. Failures while a build is under way do not count:
        each new engine gets its own engine_failures_before_rebuild tries.
        """
        self._engine_failures += 1
        self._engine_error = reason
        limit = self._settings['engine_failures_before_rebuild']
        with self._build_lock:
            if self._building():
                self._failures_toward_rebuild = 0
                return
            self._failures_toward_rebuild += 1
            if self._failures_toward_rebuild < limit:
                return
            self._failures_toward_rebuild = 0
            self._engine_rebuilds += 1
            failures = self._engine_failures
            self.engine_state = f'rebuilding the engine after {failures} failures in a row'
            self._builder = self._builder_thread({**self._settings, **self._serving})
            self._builder.start()
        self.get_logger().error(
            f'the engine {describe_engine(self._engine)} failed {failures} times in a row '
            f'(last: {reason}); rebuilding it with the same parameters (rebuild '
            f'{self._engine_rebuilds}) on a thread of its own while this one keeps trying. If '
            'it goes on failing, check the device (driver, free memory, other processes on '
            f'it), or set backend (now {self._serving["backend"]!r}) to another of '
            f'{", ".join(BACKENDS)}, or another device/backend_device')

    def _publish_frames(self):
        """Output thread: build and publish each inferred frame's messages."""
        while (item := self._inferred.get()) is not None:
            try:
                self._publish(*item)
            except Exception as error:  # whatever breaks one frame must not end the thread
                if not self.context.ok():
                    continue  # shutting down: publishers are gone, nothing to report
                self._skip(OUTPUT, f'building or publishing outputs failed '
                                   f'({type(error).__name__}): {error}')

    def _publish(self, arrived, started, decode_ms, header, left_info, left, camera, result):
        settings = self._settings
        output_settings = OutputSettings.from_settings(
            settings,
            point_cloud=(settings['publish_point_cloud']
                         and self._cloud_pub.get_subscription_count() > 0),
            depth=self._depth_pub.get_subscription_count() > 0,
            color=self._color_pub.get_subscription_count() > 0,
            confidence=self._confidence_pub.get_subscription_count() > 0)
        emit_frame_outputs(
            lambda name, message: self._publish_serialized[name](serialized_view(message)),
            outputs.copy_header(header), result, left, left_info, camera, output_settings,
            started=started, decode_ms=decode_ms, dropped_frames=self._slot.dropped,
            pool=self._geometry_pool)
        self._stats.record_frame((time.monotonic() - arrived) * 1e3)

    def _skip(self, kind: str, reason: str) -> None:
        """Count a skipped stereo set and log why (throttled per kind)."""
        self._report(kind, reason, self._stats.record_skip, 'skipping frame')

    def _report(self, kind: str, reason: str, record, action: str) -> None:
        """Count one problem with `record(kind, reason)`; log it at most once per period per kind.

        Reasons carry sizes and values, so a flood of bad input has nearly as many texts as
        messages: the throttle goes by kind, and the log line says how many it held back.
        """
        record(kind, reason)
        now = time.monotonic()
        with self._log_lock:
            if now - self._last_logged.get(kind, -ERROR_LOG_PERIOD_S) < ERROR_LOG_PERIOD_S:
                self._unlogged[kind] = self._unlogged.get(kind, 0) + 1
                return
            self._last_logged[kind] = now
            held_back = self._unlogged.pop(kind, 0)
        suffix = (f' ({held_back} more of kind {kind!r} in the last {ERROR_LOG_PERIOD_S:g} s)'
                  if held_back else '')
        self.get_logger().error(f'{action}: {reason}{suffix}')

    # Diagnostics ------------------------------------------------------------------------

    def _publish_diagnostics(self):
        stats = self._stats
        since_error = stats.seconds_since_error()
        recent_error = since_error is not None and since_error < RECENT_ERROR_S
        failures = self._engine_failures
        values = {
            'rate_hz': f'{stats.rate_hz():.2f}',
            **{f'latency_{name}_ms': f'{value:.1f}'
               for name, value in stats.latency_percentiles_ms().items()},
            'processed_frames': str(stats.processed),
            'dropped_frames': str(self._slot.dropped),
            'skipped_frames': str(stats.skipped),
            'rejected_messages': str(stats.rejected),
            **{f'skipped.{kind}': str(count)
               for kind, count in sorted(stats.problems_by_kind().items())},
            'callback_errors': str(self._guard.total),
            'last_callback_error': self._guard.last_error,
            'synchronizer_resets': str(self._inputs.resets),
            'engine_state': self.engine_state,
            'consecutive_engine_failures': str(failures),
            'engine_rebuilds': str(self._engine_rebuilds),
            'device': str(self._engine.device),
            'precision': str(self._engine.precision),
            'synchronizer': self._inputs.implementation,
            'last_error': stats.last_error,
        }
        unpaired = self._inputs.unpaired_messages()
        if unpaired is not None:
            values['unpaired_messages'] = str(unpaired)
        if failures >= self._settings['engine_failures_before_rebuild']:
            level = DiagnosticStatus.ERROR
            doing = ('and is being rebuilt' if self._building()
                     else f'(engine_state: {self.engine_state})')
            message = (f'the engine failed {failures} times in a row {doing}; '
                       f'last: {self._engine_error}')
        elif recent_error:
            level, message = DiagnosticStatus.WARN, f'skipping frames: {stats.last_error}'
        else:
            level, message = DiagnosticStatus.OK, 'running'
        status = DiagnosticStatus(
            level=level, name=f'{self.get_fully_qualified_name()}: stereo matching',
            message=message,
            hardware_id=str(self._engine.device),
            values=[KeyValue(key=key, value=value) for key, value in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_pub.publish(array)


def _parse_command_line(args) -> None:
    """Answer --help (topics and parameters) and refuse unknown non-ROS arguments."""
    parameters = '\n'.join(f'  {spec.name} (default {spec.default!r}): {spec.description}'
                           for spec in PARAMETERS)
    parser = argparse.ArgumentParser(
        prog='stereo_node', formatter_class=argparse.RawDescriptionHelpFormatter,
        description='WAVE-Stereo disparity and point clouds from rectified stereo.',
        epilog=f'inputs: {", ".join(topic for topic, _ in INPUTS)}\n'
               f'outputs: {", ".join(TOPICS.outputs[:-1])}, '  # inference_info is last
               f'~/{TOPICS.inference_info}, /diagnostics\n'
               f'parameters (--ros-args -p name:=value):\n{parameters}')
    parser.parse_args(remove_ros_args(args)[1:])


def spin_stereo_node(engine_factory: Callable[..., Any] = build_engine, args=None,
                     **node_options) -> None:
    """Run a StereoNode until shutdown; a start-up failure ends with one clear message.

    The node's own entry point and node_benchmark's node under test both run through here,
    so what is measured is what runs.
    """
    tune_for_frame_pipeline()
    profile = use_large_data_profile()
    publication = use_asynchronous_publication()
    rclpy.init(args=args)
    try:
        node = StereoNode(engine_factory, **node_options)
    except Exception as error:  # start-up problems are user errors: no traceback
        rclpy.logging.get_logger('stereo_node').fatal(
            f'cannot start: {type(error).__name__}: {error}')
        rclpy.try_shutdown()
        raise SystemExit(1)
    if profile is not None:
        node.get_logger().info(f'Fast DDS profile: {profile} ({PROFILE_VARIABLE})')
    if publication is not None:
        node.get_logger().info(f'Fast DDS publication mode: {publication} '
                               f'({PUBLICATION_MODE_VARIABLE})')
    executor = create_executor()
    executor.add_node(node)
    try:
        freeze_startup_objects()  # a Ctrl-C during its collection ends the node cleanly too
        spin_until_shutdown(executor, node.context)
    except KeyboardInterrupt:
        pass
    except RuntimeError:  # rclpy's RCLError when SIGINT shuts the context mid-wait
        if node.context.ok():
            raise
    finally:
        # ros2 launch forwards a second SIGINT after the terminal's: it must not cut the
        # clean-up short with a KeyboardInterrupt traceback.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        executor.shutdown()  # the events executor's thread must end before the process
        node.destroy_node()
        rclpy.try_shutdown()


def main(args=None):
    """Run the node; a start-up failure ends with one clear message and exit status 1."""
    _parse_command_line(sys.argv if args is None else args)
    spin_stereo_node(args=args)


if __name__ == '__main__':
    main()
