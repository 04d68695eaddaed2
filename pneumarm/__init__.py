"""pneumarm: pneumatic robot arms in MuJoCo.

Chamber and on-off valve physics run inside MuJoCo as user actuators; the paper's PWM cascade
controller (J.-Y. Lai, C.-H. Menq and R. Singh, ASME JDSMC 112(4), 1990) and others run per joint. The viewer
(:mod:`pneumarm.viewer`) and plots are optional adapters the core never imports.
"""

from pneumarm.control import MODE_FORCE, MODE_POSITION, MODE_VENT, Controller, Measurement, Plant, Reference
from pneumarm.errors import ParameterError
from pneumarm.gains import hold_duty, operating_pressure, outer_loop_gains, simplified_model
from pneumarm.metrics import StepMetrics, step_metrics
from pneumarm.models import PneumaticModel, available_models, load_model
from pneumarm.motion import Motion, MotionError, load_motion
from pneumarm.parameters import (
    ActuatorParameters,
    CascadeSettings,
    Iso6358Valve,
    OrificeValve,
    load_parameter_file,
)
from pneumarm.recording import Recording
from pneumarm.run import RunSettings, run_motion
from pneumarm.runfolder import SavedRun, load_run
from pneumarm.scenarios import run_step
from pneumarm.sensors import SensorSettings
from pneumarm.simulator import Simulator
from pneumarm.trajectory import Trajectory

__version__ = "0.1.0"

__all__ = [
    "MODE_FORCE",
    "MODE_POSITION",
    "MODE_VENT",
    "ActuatorParameters",
    "CascadeSettings",
    "Controller",
    "Iso6358Valve",
    "Measurement",
    "Motion",
    "MotionError",
    "OrificeValve",
    "ParameterError",
    "Plant",
    "PneumaticModel",
    "Recording",
    "Reference",
    "RunSettings",
    "SavedRun",
    "SensorSettings",
    "Simulator",
    "StepMetrics",
    "Trajectory",
    "available_models",
    "hold_duty",
    "load_model",
    "load_motion",
    "load_parameter_file",
    "load_run",
    "operating_pressure",
    "outer_loop_gains",
    "run_motion",
    "run_step",
    "simplified_model",
    "step_metrics",
]
