"""The controllers: the neural map of section III-B (neural gas + local linear maps),
its schedules (tolerance, learning rates, the extra-move rule) and the orientation
network of section IV; and behind one interface (controller.py; the kinds are found
by ``controller.kind`` in softarm_cli/controllers.py) the paper's map, neural-map+ (neural.py),
uncalibrated visual servoing with Broyden-estimated Jacobians (broyden.py) and locally weighted regression over a memory (table.py).
Pure numpy, no I/O, no clock.
"""

from softarm_cli.control.controller import Controller, ControllerKind, Reach
from softarm_cli.control.network import (NeuralMap, OrientationMap, OrientationNetworkConfig,
                                         PositionStats, Ranking, orientation_config)
from softarm_cli.control.schedules import (ORIENTATION_RATE_TIME_SCALE, error_euclid_px,
                                           error_max_px, extra_move, learning_rate, move_kind,
                                           orientation_learning_rate, tolerance_px)

__all__ = ["Controller", "ControllerKind", "Reach", "NeuralMap", "OrientationMap",
           "OrientationNetworkConfig", "PositionStats", "Ranking", "orientation_config",
           "ORIENTATION_RATE_TIME_SCALE", "error_euclid_px", "error_max_px", "extra_move",
           "learning_rate", "move_kind", "orientation_learning_rate", "tolerance_px"]
