"""One builder, two robot sides: the simulated and the hardware robot sides export the same
robot-side ports (names, sizes, value types), and the one builder wires either to the autonomy."""

import pytest
from pydrake.lcm import DrakeLcm
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from drake_dock.config.scenario import load_scenario
from drake_dock.diagram.builder import build_diagram
from drake_dock.diagram.ports import (
    OPTIONAL_ROBOT_INPUTS,
    OPTIONAL_ROBOT_OUTPUTS,
    ROBOT_INPUTS,
    ROBOT_OUTPUTS,
)
from drake_dock.diagram.sim_robot import SimulatedRobot
from drake_dock.hardware.robot_io import HardwareRobot
from drake_dock.util.paths import DIAGRAMS_DIR


def _port_types(system, names, kind):
    """{name: size (vector) or value type (abstract)} of a system's ports called ``names``."""
    get = system.GetOutputPort if kind == "output" else system.GetInputPort
    types = {}
    for name in names:
        port = get(name)
        if port.get_data_type().name == "kVectorValued":
            types[name] = port.size()
        else:
            types[name] = type(port.Allocate().get_value())
    return types


def _hardware_scenario(variant, tmp_path):
    overrides = f"lcm: {{url: 'memq://'}}\nhardware: {{log_path: '{tmp_path / 'log.lcmlog'}'}}"
    return load_scenario(DIAGRAMS_DIR / variant, data=overrides)


@pytest.mark.parametrize("variant", ["hardware_lcm.yaml", "hardware_mavlink.yaml"])
def test_both_robot_sides_export_the_same_ports(variant, tmp_path):
    # VTK: this process renders with VTK elsewhere, and one process takes one engine kind.
    sim = SimulatedRobot(load_scenario(DIAGRAMS_DIR / "sim.yaml", data="camera: {renderer: vtk}"))
    hardware = HardwareRobot(_hardware_scenario(variant, tmp_path), drake_lcm=DrakeLcm("memq://"))
    try:
        for names, kind in ((ROBOT_OUTPUTS, "output"), (ROBOT_INPUTS, "input")):
            assert _port_types(hardware, names, kind) == _port_types(sim, names, kind)
        assert _port_types(sim, ROBOT_OUTPUTS, "output") == {
            "robot_state": 6,
            "color_image": ImageRgba8U,
            "depth_image": ImageDepth32F,
            "frame_time": 1,
            "data_age": 2,
        }
        # The colour window: the simulated camera draws it, the hardware's sends whole frames.
        assert _port_types(sim, OPTIONAL_ROBOT_OUTPUTS, "output") == {
            "color_image_window": ImageRgba8U
        }
        assert _port_types(sim, OPTIONAL_ROBOT_INPUTS, "input") == {"color_window": 4}
        assert not any(hardware.HasOutputPort(name) for name in OPTIONAL_ROBOT_OUTPUTS)
        assert not any(hardware.HasInputPort(name) for name in OPTIONAL_ROBOT_INPUTS)
    finally:
        hardware.close()


@pytest.mark.parametrize("variant", ["hardware_lcm.yaml", "hardware_mavlink.yaml"])
def test_the_builder_connects_every_autonomy_input_on_either_side(variant, tmp_path):
    scenario = _hardware_scenario(variant, tmp_path)
    built = build_diagram(scenario, robot=HardwareRobot(scenario, drake_lcm=DrakeLcm("memq://")))
    try:
        autonomy, robot = built.commander, built.robot
        assert autonomy.get_name() == "autonomy" and isinstance(robot, HardwareRobot)
        inputs = {autonomy.get_input_port(i).get_name() for i in range(autonomy.num_input_ports())}
        assert inputs == set(ROBOT_OUTPUTS) | set(OPTIONAL_ROBOT_OUTPUTS)
        # The hardware cameras send whole frames: the colour window is not connected.
        context = built.diagram.CreateDefaultContext()
        window = autonomy.GetInputPort("color_image_window")
        assert not window.HasValue(autonomy.GetMyContextFromRoot(context))
        # The status inputs of the hardware side are fed by the autonomy's outputs of that name.
        context = built.diagram.CreateDefaultContext()
        robot_context = robot.GetMyContextFromRoot(context)
        for name in ("phase", "weights", "abort_reason"):
            assert robot.GetInputPort(name).HasValue(robot_context), name
    finally:
        built.close()
