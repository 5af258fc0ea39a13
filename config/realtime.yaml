# stereo_node at camera rate on a CPU (wave_stereo_ros): the compact network, its measured best
# settings. Pass it instead of, or after, stereo_node.yaml; what it does not set keeps its default:
#   ros2 launch wave_stereo_ros stereo.launch.py params_file:=$(ros2 pkg prefix wave_stereo_ros)/share/wave_stereo_ros/config/realtime.yaml
# The offline tools read it too: `evaluate --bundled-sample --params-file config/realtime.yaml`.
# What it gives, and on which CPU: docs/deployment.md.
/**:
  ros__parameters:
    weights: "compact"        # the CPU-sized variant's bundled weights (weights/COMPACT_MODEL_CARD.md)
    backend: "auto"           # openvino on a CPU, torch on a CUDA GPU
    precision: "auto"         # bf16 where OpenVINO reports it (AMX, avx512_bf16), else fp32
    network_scale: 0.75       # a 640x384 camera runs the network at 480x288
    iterations: 3             # 2 loses accuracy; 6 gains on synthetic scenes for ~30 % more time (docs/deployment.md)
    warmup_width: 640         # export and compile for this camera size at start-up; set your
    warmup_height: 384        # camera's (0 and 0: on the first frame instead)
