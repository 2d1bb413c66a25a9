"""Topic names (MCAP) and entity paths (Rerun): the one place both are spelled."""

# MCAP topics
CAMERA_TOPICS = ("/camera1/image", "/camera2/image")  # foxglove.CompressedImage (PNG)
TARGET = "/softarm/target"
MOVE = "/softarm/move"
PRESSURE_COMMAND = "/softarm/pressure_command"
LIGHTS = "/softarm/lights"
GROUND_TRUTH = "/softarm/ground_truth"
STEP = "/softarm/step"
NOTE = "/softarm/note"
NEURAL_MAP = "/softarm/neural_map"
SNAPSHOT_ATTACHMENT_PREFIX = "network/step-"  # attachment name: network/step-000100.npz
FINAL_SNAPSHOT = "network/final.npz"

# MCAP metadata records
META_RUN = "softarm.run"  # command line, seed, versions, start time
META_CONFIG = "softarm.config"  # {"toml": <complete config>}

# Rerun entity paths
CAMERA_ENTITIES = ("cameras/camera1", "cameras/camera2")
RR_TIMELINE_STEP = "step"
RR_TIMELINE_MOVE = "move"
RR_TIMELINE_CLOCK = "arm_time"
