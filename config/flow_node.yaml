# Default parameters of semarflow_ros/flow_node (ROS 2 parameter file).
# Use: flow_node --ros-args --params-file config/flow_node.yaml
# or the launch file: launch/flow_node.launch.py (params_file:=...).
# Parameters marked read-only need a node restart to change.
/**:
  ros__parameters:
    # Model checkpoint (.pt); empty = the bundled model (read-only)
    checkpoint: ""
    # Torch device: auto, cpu, cuda, cuda:N (read-only)
    device: "auto"
    # Inference precision: auto (bf16 on CPUs with AMX / AVX512-BF16, else fp32; fp16 on CUDA), fp32, bf16, fp16 (CUDA) (read-only)
    precision: "auto"
    # Inference engine: auto (openvino on the CPU, torch on CUDA), torch, openvino or onnxruntime (CPU fp32); graph engines export once and cache (read-only)
    engine: "auto"
    # Flow refinement at the image resolution: none; variational (OpenCV's variational refinement); dis (OpenCV DIS started from the network's flow, then variational: the most precise flow, 0.1-0.25 s more per pair on one CPU thread) (read-only)
    refine: "none"
    # Network input height in px (multiple of 64); 0 = the model's recommended size (read-only)
    input_height: 0
    # Network input width in px (multiple of 64); 0 = the model's recommended size (read-only)
    input_width: 0
    # Label ids on `semantic`: Cityscapes trainid (0-18) or labelid (0-33); 255 = ignore
    semantic_format: "trainid"
    # Label maps of a model with semantic input: topic (subscribe `semantic`) or none (camera only: all-ignore maps, ungated motion_boundary, less precise flow; docs/node.md) (read-only)
    semantic_source: "topic"
    # Seconds without a label map while images arrive before the semantic stream counts as stopped (/diagnostics WARN, throttled warning)
    semantic_timeout: 1.0
    # When the semantic stream stopped: wait (no flow until maps come back) or blank (go on with all-ignore maps and ungated boundaries until they do)
    semantic_fallback: "wait"
    # Max stamp difference (s) between an image and its semantic map
    sync_tolerance: 0.01
    # Max time (s) between the two frames of a pair; a larger gap resets the pair
    max_frame_gap: 0.5
    # Subscription depth and synchronizer buffer per topic (read-only)
    queue_size: 10
    # Subscription reliability: best_effort (sensor data QoS) or reliable (read-only)
    qos_reliability: "best_effort"
    # Camera input: raw (sensor_msgs/Image on `image`) or compressed (sensor_msgs/CompressedImage, JPEG or PNG, on `image/compressed`) (read-only)
    image_transport: "raw"
    # Label maps: raw (sensor_msgs/Image on `semantic`) or compressed (PNG only, lossless, on `semantic/compressed`) (read-only)
    semantic_transport: "raw"
    # Publish `flow_color` (rgb8 colour-wheel rendering)
    publish_color: true
    # Publish `occlusion` (costs a backward flow pass per frame)
    publish_occlusion: false
    # Motion boundary: min local flow difference (px) over a 3x3 window
    boundary_threshold: 1.0
    # Motion boundary: min local flow difference relative to the flow magnitude
    boundary_relative: 0.05
    # Motion boundary: max distance (px) to a semantic edge of `boundary_classes`
    boundary_semantic_radius: 3
    # Classes gating motion boundaries: trainId names, ids, or groups (vehicles, persons, two_wheelers, poles, dynamic, sky)
    boundary_classes: ["persons", "vehicles", "two_wheelers", "poles"]
