"""mosaic_drake: MOSAIC (MOdule Selection And Identification for Control) on Drake.

Samejima, Katagiri, Doya & Kawato (2006), "Symbolization and imitation learning of motion sequence
using competitive modules": modules pairing a linear forward model with an LQR controller, mixed by a
responsibility signal whose dominant module over time is the movement's symbol sequence.
"""

from .acrobot import (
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
from .controller import AddMosaicController, MosaicController
from .errors import InvalidParameterError, MosaicError, SimulationFailedError
from .mixer import ResponsibilityMixer, responsibility
from .module_systems import AddForwardModels, AddModuleControllers
from .modules import ControllerSynthesisError, Module, build_modules, synthesize_controller, wrap_angles
from .noise import AddTorqueNoise
from .swingup import SuccessRegion, SwingUpConfig, SwingUpResult, SwingUpRunner, simulate_swingup
from .symbols import SymbolRun, dominant_modules, symbol_runs, symbol_sequence

__version__ = "0.1.0"

__all__ = [name for name in dir() if not name.startswith("_")]
