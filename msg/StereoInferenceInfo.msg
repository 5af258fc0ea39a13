# How the network produced one published disparity image.
# One message per DisparityImage, with the same header.

std_msgs/Header header

# Size of the image the network ran on, after scaling and before padding.
uint32 network_width
uint32 network_height
# Factor applied to the input before the network (1.0 = native; < 1 when max_disparity > 192).
float32 scale

# Refinement iterations run, and how many of them injected PGCP global context.
uint32 iterations
uint32 pgcp_injections

# Where and how the network ran, e.g. "cuda:0" / "fp16".
string device
string precision

# Per-stage latency in milliseconds.
float32 decode_ms
float32 inference_ms
float32 point_cloud_ms
float32 total_ms

# Stereo pairs dropped so far because a newer pair arrived while the network was busy.
uint64 dropped_frames
