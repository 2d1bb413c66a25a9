"""The SoftArm on servo-drive units over RS-232 (docs/serial-protocol.md).

``protocol`` is the line protocol, pure encode/decode; ``arm.SerialArm`` implements the
``Arm`` protocol over pyserial; ``emulator.Emulator`` serves the simulated arm on
pseudo-terminals and its cameras as MJPEG (``softarm emulate``). Only
``arm/factory.py`` picks this backend.
"""
