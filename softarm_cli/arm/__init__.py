"""The Arm protocol and its backends (sim: MuJoCo; serial: servo-drive units)."""
