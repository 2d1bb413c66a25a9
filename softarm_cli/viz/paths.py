"""Rerun entity paths and timeline names: the one place the view's layout is spelled.

Paths have no leading slash (Rerun adds it; ``viz/rrd.py`` takes them either way).
Everything below a camera entity (``f"{CAMERAS[i]}/{IMAGE}"``) is in that camera's
image pixels; everything below ``ARM`` is in the world frame, mm, z up. MCAP topics
are another vocabulary and live in ``record/topics.py``.
"""

# timelines every row carries
TIMELINE_STEP = "step"  # sequence: learning step
TIMELINE_MOVE = "move"  # sequence: index of the observation in the run
TIMELINE_CLOCK = "arm_time"  # duration: the arm's clock, s

CAMERAS = ("cameras/camera1", "cameras/camera2")

# below each camera entity, image pixels
IMAGE = "image"  # the camera frame (EncodedImage PNG, or Image)
LIGHTS = "lights"  # Points2D: the lights vision found in this frame
TARGET = "target"  # Points2D: the target u of this step
REACH_POINTS = "reach/points"  # Points2D: v after the coarse move, then after each fine move
REACH_PATH = "reach/path"  # LineStrips2D: the path coarse -> fine -> fine ...
REACH = (REACH_POINTS, REACH_PATH)  # each gets a flat Clear at every new target
MAP_NEURONS = "map/neurons"  # Points2D: w_k projected into this camera
MAP_EDGES = "map/edges"  # LineStrips2D: competitive Hebbian edges between neurons
CYLINDER_OUTLINE = "cylinder/outline"  # LineStrips2D: the grasp demo's detected silhouette
CYLINDER_AXIS = "cylinder/axis"  # LineStrips2D: its centre and axis as vision found them

# 3D view of the arm from the simulator's ground truth, world frame, mm, z up
ARM = "arm"
ARM_GRIPPER = "arm/gripper"  # Points3D: light 1, light 2 and their midpoint (the gripper)
ARM_TRAJECTORY = "arm/trajectory"  # LineStrips3D: the gripper's recent positions
ARM_CHAIN = "arm/chain"  # LineStrips3D: mount -> joints -> gripper (when known)
ARM_TARGET = "arm/target"  # Points3D: the target's gripper position
ARM_MOUNT = "arm/mount"  # Points3D: the top (shoulder) joint
ARM_CAMERAS = ("arm/cameras/camera1", "arm/cameras/camera2")  # Pinhole frusta
ARM_CYLINDER = "arm/cylinder"  # Cylinders3D: the grasp demo's cylinder, ground truth
ARM_CYLINDER_SEEN = "arm/cylinder_detected"  # LineStrips3D: its axis as the cameras placed it

# time series (Scalars; entities with several series name them in a static SeriesLines)
ERROR = "plots/error_px"  # after every move: max-norm error, Euclidean error, tolerance
ERROR_SERIES = ("max-norm error", "Euclidean error", "tolerance")
STEP_ERROR = "plots/step_error_px"  # per learning step: after the coarse move, final
STEP_ERROR_SERIES = ("after the coarse move", "final")
FINE_MOVES = "plots/fine_moves"  # fine and extra moves per learning step
TOLERANCE = "plots/tolerance_px"  # tol(t) of eq. (13) per learning step
PRESSURES = "plots/pressure_psi"  # one series per joint: every pressure command
TEMPERATURES = "plots/temperature_c"  # one series per joint: tube temperature
NOTES = "notes"  # TextLog
