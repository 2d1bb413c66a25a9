"""MCAP topic, metadata and attachment names: the one place the recording's names are spelled.

Rerun entity paths are the view's business and live in ``viz/paths.py``.
"""

# MCAP topics
# foxglove.CompressedVideo (H.264) or foxglove.CompressedImage (PNG), by record.frames
CAMERA_TOPICS = ("/camera1/image", "/camera2/image")
# a video camera channel's metadata: the frames' true size, px (the stream pads odd sizes)
CAMERA_WIDTH_KEY, CAMERA_HEIGHT_KEY = "width_px", "height_px"
TARGET = "/softarm/target"
MOVE = "/softarm/move"
PRESSURE_COMMAND = "/softarm/pressure_command"
LIGHTS = "/softarm/lights"
GROUND_TRUTH = "/softarm/ground_truth"
STEP = "/softarm/step"
NOTE = "/softarm/note"
NEURAL_MAP = "/softarm/neural_map"
CYLINDER = "/softarm/cylinder"  # the grasp demo's detection of the cylinder
CYLINDER_TRUTH = "/softarm/cylinder_truth"
GRIPPER = "/softarm/gripper"
GRASP_TRIAL = "/softarm/grasp_trial"
MEASUREMENT = "/softarm/measurement"  # `softarm characterize`
# only a `softarm grasp demo` recording has messages on these
DEMO_TOPICS = (CYLINDER, CYLINDER_TRUTH, GRIPPER, GRASP_TRIAL)
SNAPSHOT_ATTACHMENT_PREFIX = "network/step-"  # attachment name: network/step-000100.npz
FINAL_SNAPSHOT = "network/final.npz"

# MCAP metadata records
META_RUN = "softarm.run"  # command line, seed, versions, start time
META_CONFIG = "softarm.config"  # {"toml": <complete config>}
