"""mosaic_drake: MOSAIC (MOdule Selection And Identification for Control) on Drake.

Samejima, Katagiri, Doya & Kawato (2006), "Symbolization and imitation learning of motion sequence
using competitive modules": modules pairing a linear forward model with an LQR controller, mixed by a
responsibility signal whose dominant module over time is the movement's symbol sequence.

The layers, each importing only those before it:

* ``core``: module records, wrap, the sign-trick LQR, the responsibility math, symbols, the learner's
  estimator, errors and input checks;
* ``plants``: one file per plant (the acrobot, the pendulum, the cart-pole), found by name;
* ``systems``: the Drake systems (``module_i``, the mixer, MOSAIC's controller and observer as one
  ``Diagram`` each, noise, the online learner, the unsampled form for analysis) and the ``Add…`` builders;
* ``storage``: teacher files and atomic writes; ``viz``: Meshcat, figures, diagram pictures;
* ``experiments``: configs and the ``Make…Diagram`` functions of swing-up, observe, imitate, sweep, learn;
* ``cli``: the ``mosaic-drake`` command.
"""

from .core.errors import InvalidParameterError, MosaicError, SimulationFailedError
from .core.modules import (
    ControllerSynthesisError,
    Module,
    build_modules,
    check_modules,
    synthesize_controller,
    wrap_angles,
)
from .core.responsibility import responsibility
from .core.symbols import SymbolRun, dominant_modules, symbol_runs, symbol_sequence
from .experiments.config import ObserveConfig, SuccessRegion, SweepConfig, SwingUpConfig, load_config
from .experiments.imitate import imitate, learner_config
from .experiments.learn import LearnConfig, run_learning
from .experiments.observe import MakeObserverDiagram, Observation, observe
from .experiments.sweep import run_sweep
from .experiments.swingup import MakeSwingUpDiagram, SwingUpResult, SwingUpRunner, simulate_swingup
from .storage.teacher import Teacher, load_teacher, save_teacher
from .plants import PLANTS, PlantSpec, plant_spec, register_plant
from .plants.acrobot import (
    ACROBOT_ANGLE_INDICES,
    ACROBOT_EQUILIBRIA,
    PAPER_ACROBOT,
    AcrobotParameters,
    AddAcrobot,
    acrobot_context,
    acrobot_modules,
    acrobot_reward_model,
    set_acrobot_parameters,
)
from .systems.analysis import CheckedLinearize, MakeUnsampledMosaicController, pinned_log_prior
from .systems.controller import (
    AddMosaicController,
    AddMosaicObserver,
    MakeMosaicController,
    MakeMosaicObserver,
    MosaicController,
    MosaicObserver,
)
from .systems.mixer import ResponsibilityMixer
from .systems.module import AddForwardModels, AddModuleControllers, AddMosaicModule, MakeMosaicModule, MosaicModule
from .systems.noise import AddTorqueNoise
from .viz.meshcat import AddMosaicVisualizer, AddTeacherGhost, write_recording
from .viz.recording import HtmlRecording, SceneGraphRecorder

__version__ = "0.2.0"

#: The public names, by layer: no subpackage and no deprecated alias (``AddForwardModels`` and
#: ``AddModuleControllers`` stay importable from here, outside ``__all__``).
__all__ = [
    # Drake systems and their builders
    "MakeMosaicController", "AddMosaicController", "MosaicController", "MakeMosaicObserver",
    "AddMosaicObserver", "MosaicObserver", "MakeMosaicModule", "AddMosaicModule", "MosaicModule",
    "ResponsibilityMixer", "AddTorqueNoise", "MakeUnsampledMosaicController", "CheckedLinearize",
    "pinned_log_prior",
    # plants
    "PLANTS", "PlantSpec", "plant_spec", "register_plant", "AddAcrobot", "AcrobotParameters", "PAPER_ACROBOT",
    "ACROBOT_ANGLE_INDICES", "ACROBOT_EQUILIBRIA", "acrobot_context", "acrobot_modules",
    "acrobot_reward_model", "set_acrobot_parameters",
    # modules, responsibility and symbols
    "Module", "build_modules", "check_modules", "synthesize_controller", "wrap_angles",
    "ControllerSynthesisError", "responsibility", "SymbolRun", "dominant_modules", "symbol_runs",
    "symbol_sequence",
    # experiments and their configs
    "SwingUpConfig", "SuccessRegion", "ObserveConfig", "SweepConfig", "LearnConfig", "load_config",
    "MakeSwingUpDiagram", "SwingUpRunner", "SwingUpResult", "simulate_swingup", "MakeObserverDiagram",
    "Observation", "observe", "imitate", "learner_config", "run_sweep", "run_learning",
    # teachers, views and errors
    "Teacher", "load_teacher", "save_teacher", "AddMosaicVisualizer", "AddTeacherGhost", "HtmlRecording",
    "SceneGraphRecorder", "write_recording", "MosaicError", "InvalidParameterError", "SimulationFailedError",
]
