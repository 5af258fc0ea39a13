# Defaults of stereo_node (wave_stereo_ros); launch/stereo.launch.py passes this file.
# Every parameter can also be changed at run time, e.g. `ros2 param set /stereo/stereo_node iterations 4`.
/**:
  ros__parameters:
    # Engine. An empty weights path loads the bundled default checkpoint.
    weights: ""
    device: "auto"            # torch backend: auto, cpu, cuda, cuda:N
    precision: "auto"         # auto (bf16 where the runtime reports it, else fp32), fp32, fp16, bf16
    backend: "auto"           # auto (torch on a CUDA GPU, else openvino), torch, onnxruntime, openvino
    backend_device: ""        # onnxruntime: cpu, cuda[:N], tensorrt[:N]; openvino: CPU, GPU[.N], NPU
    iterations: 8             # 1..32, the paper uses 8
    max_disparity: 192        # input pixels; above 192 the input is scaled down
    pgcp_every: 3             # PGCP every K iterations; 0 disables it
    upsample_mode: "consistency_guided"   # or "standard"
    network_scale: 1.0        # 0.05..1: run the network on the pair scaled by this
    scale_upsampling: "bilinear"          # or "guided" (edge-aware, by the left image)
    engine_failures_before_rebuild: 3     # 1..1000 failed frames in a row: ERROR, rebuild the engine
    warmup_width: 0           # camera size to export/compile for at start-up (0, 0: first frame)
    warmup_height: 0

    # Input synchronization and QoS.
    approximate_sync: false
    slop: 0.01                # seconds, approximate sync only
    queue_size: 10
    future_stamp_tolerance: 1.0   # seconds; inputs stamped further ahead of the clock are rejected
    reliable_qos: false       # true for `ros2 bag play`; false = SensorData (best effort)
    image_transport: "raw"    # or "compressed": subscribe to <image topic>/compressed (jpeg/png)

    # Outputs. Cloud, color and confidence are only computed while they have subscribers.
    publish_point_cloud: true
    point_cloud:
      use_color: true
      min_depth: 0.0          # metres
      max_depth: 100.0        # metres
      decimation: 1           # keep every N-th row and column
    depth:
      encoding: "32FC1"       # 32FC1 (m, NaN invalid) or 16UC1 (mm, 0 invalid); uses the depth limits above
    confidence_threshold: 0.0 # pixels below it are published as invalid
