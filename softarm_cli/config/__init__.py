"""Experiment configuration: TOML -> typed, frozen dataclasses, validated on load.

The TOML file is the single source of truth. The package keeps the machinery apart
from the schemas: ``fields.py`` (how a key is declared: ``field_spec``), ``schema.py``
(the sections and :class:`Config`, and the rules across keys), ``machinery.py``
(``load_config``, ``--set``, the migration of older keys, ``dump_toml``). A
controller kind's settings live beside its code (``[controller.settings]``). Every
public name is here too, so ``from softarm_cli.config import load_config`` is the way
in.
"""

from softarm_cli.config.fields import (  # noqa: F401
    field_spec,
)
from softarm_cli.config.schema import (  # noqa: F401
    RunConfig,
    ArmConfig,
    PlantConfig,
    ActuatorConfig,
    HysteresisConfig,
    RelaxationConfig,
    DriftConfig,
    SettleConfig,
    CAMERA_REACH_MM,
    CAMERA_MIN_SIGHT_MM,
    CameraConfig,
    CcdConfig,
    LightsConfig,
    VisionConfig,
    NetworkConfig,
    ControllerConfig,
    ToleranceConfig,
    FineMoveConfig,
    ApproachConfig,
    TargetsConfig,
    GraspConfig,
    ViewConfig,
    RecordConfig,
    EmulatorConfig,
    WorkcellConfig,
    Config,
    validate_whole,
    pressure_step_psi,
)
from softarm_cli.config.machinery import (  # noqa: F401
    build_table,
    migrate,
    config_from_dict,
    load_config,
    read_toml,
    set_key,
    config_from_toml,
    dump_toml,
)
