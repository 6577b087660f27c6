"""The option strings of the scenario and the command line, one tuple each: the scenario checks,
the CLI's choices and the code that dispatches on them all read these."""

from typing import Literal, get_args

# weighting.mode: the hybrid scheduler (5.15)-(5.17).
WeightingMode = Literal["discrete", "ratio", "softmax"]
WEIGHTING_MODES: tuple[str, ...] = get_args(WeightingMode)
# control.solver: the QP / NLP solver; control.formulation; control.controller.
Solver = Literal["osqp", "daqp", "clarabel", "snopt", "ipopt"]
SOLVERS: tuple[str, ...] = get_args(Solver)
NLP_SOLVERS: tuple[str, ...] = ("snopt", "ipopt")
Formulation = Literal["rti", "nlp"]
FORMULATIONS: tuple[str, ...] = get_args(Formulation)
Controller = Literal["mpvs", "ibvs", "pbvs"]
CONTROLLERS: tuple[str, ...] = get_args(Controller)
# io: the robot side; HARDWARE_IO the ones `drake-dock hardware` flies.
Io = Literal["sim", "lcm", "mavlink", "ros2"]
IO_KINDS: tuple[str, ...] = get_args(Io)
HARDWARE_IO: tuple[str, ...] = ("lcm", "mavlink", "ros2")
# camera.renderer: Drake's render engine.
Renderer = Literal["vtk", "gl"]
RENDERERS: tuple[str, ...] = get_args(Renderer)
# camera.depth_model and actuation.thrusters.
DepthModel = Literal["gaussian", "stereo"]
DEPTH_MODELS: tuple[str, ...] = get_args(DepthModel)
ThrusterModel = Literal["continuous", "pwm"]
THRUSTER_MODELS: tuple[str, ...] = get_args(ThrusterModel)
# What commands the thrust in a hardware run: the autonomy, or a stand-in for link checks.
HardwareController = Literal["autonomy", "hold", "zero"]
HARDWARE_CONTROLLERS: tuple[str, ...] = get_args(HardwareController)
# What the vehicle emulator's camera publishes: renders of the scenario, or a grey wall.
EmulatorRenderer = Literal["render", "synthetic"]
EMULATOR_RENDERERS: tuple[str, ...] = get_args(EmulatorRenderer)


def one_of(options: tuple[str, ...]) -> str:
    """'a, b or c' for error messages."""
    return ", ".join(options[:-1]) + " or " + options[-1] if len(options) > 1 else options[0]
