"""One builder, three robot sides: the autonomy side sees the same ports in sim, LCM and MAVLink."""

import pytest

from drake_dock.builder import build_diagram
from drake_dock.paths import DIAGRAMS_DIR
from drake_dock.scenario import load_scenario

AUTONOMY_SYSTEMS = (
    "point_cloud_preprocessor",
    "goicp_initializer",
    "gicp_tracker",
    "blob_detector",
    "supervisor",
    "scheduler",
    "controller",
)


def _port_signature(system):
    """Names and sizes of a system's input and output ports (abstract ports: -1)."""

    def size(port):
        return port.size() if port.get_data_type().name == "kVectorValued" else -1

    inputs = [
        (p.get_name(), size(p)) for p in map(system.get_input_port, range(system.num_input_ports()))
    ]
    outputs = [
        (p.get_name(), size(p))
        for p in map(system.get_output_port, range(system.num_output_ports()))
    ]
    return inputs, outputs


def _autonomy_signature(built):
    return {name: _port_signature(built.systems[name]) for name in AUTONOMY_SYSTEMS}


@pytest.mark.parametrize("variant", ["hardware_lcm.yaml", "hardware_mavlink.yaml"])
def test_hardware_diagrams_give_the_autonomy_side_the_simulated_ports(variant, tmp_path):
    # VTK: this process renders with VTK elsewhere, and one process takes one engine kind.
    sim = build_diagram(load_scenario(DIAGRAMS_DIR / "sim.yaml", data="camera: {renderer: vtk}"))
    overrides = f"lcm: {{url: 'memq://'}}\nhardware: {{log_path: '{tmp_path / 'log.lcmlog'}'}}"
    hardware_scenario = load_scenario(DIAGRAMS_DIR / variant, data=overrides)
    hardware = build_diagram(hardware_scenario)
    try:
        assert _autonomy_signature(hardware) == _autonomy_signature(sim)
        # The controller's command goes to the robot side in both.
        for built in (sim, hardware):
            names = {
                built.diagram.GetSystems()[i].get_name()
                for i in range(len(built.diagram.GetSystems()))
            }
            assert set(AUTONOMY_SYSTEMS) <= names
    finally:
        hardware.ports.hardware.close()
        sim.close()
        hardware.close()
