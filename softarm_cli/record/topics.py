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
RR_TIMELINE_STEP = "step"  # sequence: learning step
RR_TIMELINE_MOVE = "move"  # sequence: index of the observation in the run
RR_TIMELINE_CLOCK = "arm_time"  # duration: the arm's clock, s

# below each camera entity (f"{CAMERA_ENTITIES[i]}/{RR_IMAGE}"), all in image pixels
RR_IMAGE = "image"  # the camera frame (EncodedImage PNG, or Image)
RR_LIGHTS = "lights"  # Points2D: the lights vision found in this frame
RR_TARGET = "target"  # Points2D: the target u of this step
RR_REACH = "reach"  # cleared (recursively) at every new target
RR_REACH_POINTS = "reach/points"  # Points2D: v after the coarse move, then after each fine move
RR_REACH_PATH = "reach/path"  # LineStrips2D: the path coarse -> fine -> fine ...
RR_MAP_NEURONS = "map/neurons"  # Points2D: w_k projected into this camera
RR_MAP_EDGES = "map/edges"  # LineStrips2D: competitive Hebbian edges between neurons

# 3D view of the arm from the simulator's ground truth, world frame, mm, z up
RR_ARM = "arm"
RR_ARM_GRIPPER = "arm/gripper"  # Points3D: light 1, light 2 and their midpoint (the gripper)
RR_ARM_TRAJECTORY = "arm/trajectory"  # LineStrips3D: the gripper's recent positions
RR_ARM_CHAIN = "arm/chain"  # LineStrips3D: mount -> joints -> gripper (when known)
RR_ARM_TARGET = "arm/target"  # Points3D: the target's gripper position
RR_ARM_MOUNT = "arm/mount"  # Points3D: the top (shoulder) joint
RR_ARM_CAMERAS = ("arm/cameras/camera1", "arm/cameras/camera2")  # Pinhole frusta

# time series (Scalars; entities with several series name them in a static SeriesLines)
RR_ERROR = "plots/error_px"  # after every move: max-norm error, Euclidean error, tolerance
RR_ERROR_SERIES = ("max-norm error", "Euclidean error", "tolerance")
RR_STEP_ERROR = "plots/step_error_px"  # per learning step: after the coarse move, final
RR_STEP_ERROR_SERIES = ("after the coarse move", "final")
RR_FINE_MOVES = "plots/fine_moves"  # fine and extra moves per learning step
RR_TOLERANCE = "plots/tolerance_px"  # tol(t) of eq. (13) per learning step
RR_PRESSURES = "plots/pressure_psi"  # one series per joint: every pressure command
RR_TEMPERATURES = "plots/temperature_c"  # one series per joint: tube temperature
RR_NOTES = "notes"  # TextLog
