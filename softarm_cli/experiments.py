"""The experiments by name: the built-ins and those installed packages add through the
``softarm.experiments`` entry-point group (softarm_cli/registry.py).

A name stands for an experiment class (sessions/experiment.py's protocol: built from a
:class:`~softarm_cli.sessions.experiment.Setup`, then start, step, snapshot, note),
which the one assembly (runner.run_experiment) builds and the one loop
(sessions/loop.py) runs: ``train``, ``evaluate``, ``grasp-train``, ``grasp-evaluate``,
``grasp-demo``, ``characterize``, and a plug-in's through `softarm run NAME`. Nothing
here blocks, but the first lookup imports the plug-ins' modules.
"""

from __future__ import annotations

from softarm_cli.registry import Registry
from softarm_cli.sessions.characterize import CharacterizeExperiment
from softarm_cli.sessions.demo import DemoExperiment
from softarm_cli.sessions.grasp import GraspEvaluateExperiment, GraspTrainExperiment
from softarm_cli.sessions.position import EvaluateExperiment, TrainExperiment

EXPERIMENTS: Registry = Registry("experiment", "softarm.experiments")
for _name, _cls in (("train", TrainExperiment), ("evaluate", EvaluateExperiment),
                    ("grasp-train", GraspTrainExperiment),
                    ("grasp-evaluate", GraspEvaluateExperiment),
                    ("grasp-demo", DemoExperiment), ("characterize", CharacterizeExperiment)):
    EXPERIMENTS.register(_name)(_cls)
