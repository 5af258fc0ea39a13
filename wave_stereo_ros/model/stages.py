"""Names of the forward pass's profiler ranges, in the order of the paper's runtime table."""

STAGES = ("wave_stereo/feature_extraction", "wave_stereo/cost_volume_aggregation",
          "wave_stereo/initial_regression", "wave_stereo/gwce_gru", "wave_stereo/pgcp",
          "wave_stereo/upsampling", "wave_stereo/hidden_context")
