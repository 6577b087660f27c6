"""The port contract between the robot side and the autonomy side of the docking diagram.

Each robot side (the simulated one, :class:`drake_dock.diagram.sim_robot.SimulatedRobot`, and
the hardware one, :class:`drake_dock.hardware.robot_io.HardwareRobot`) is one sub-diagram that
exports the ports named here, so the controller never knows which one it talks to (the pattern of
``MakeHardwareStation`` in RussTedrake/manipulation). The builder connects the two sides by
port name: every input of one side that has an output of the same name on the other.
"""

from pydrake.systems.framework import DiagramBuilder, System

# Outputs every robot side exports.
ROBOT_OUTPUTS = {
    # Planar state x6 = [x, y, yaw, vx, vy, omega] in the map frame (plant state or odometry).
    "robot_state": "vector 6",
    # Colour image (ImageRgba8U) of the RGB-D camera, optical frame O.
    "color_image": "ImageRgba8U",
    # Depth image (ImageDepth32F, metres; +inf or 0 = no return), registered to the colour image.
    "depth_image": "ImageDepth32F",
    # Capture time of the current frame [s, the camera's clock: simulated time, or the sender's
    # wall clock on hardware].
    "frame_time": "vector 1",
    # Age [s] of the newest odometry and camera data (odometry, camera).
    "data_age": "vector 2",
}
# Inputs every robot side exports.
ROBOT_INPUTS = {
    # Thrust command u in [-1, 1]^4, eq. (3.3)-(3.4).
    "thrust_command": "vector 4",
}
# Outputs and inputs that only some robot sides have (the autonomy works without them): a camera
# that draws a window of the colour frame alone (the simulated one, camera.color_window) takes the
# blob detector's search window and gives that drawing.
OPTIONAL_ROBOT_OUTPUTS = {
    # The colour image drawn within color_window only (ImageRgba8U; zeros elsewhere).
    "color_image_window": "ImageRgba8U",
}
OPTIONAL_ROBOT_INPUTS = {
    # x0, y0, x1, y1 [px] of the blob detector's next search window (zeros: none).
    "color_window": "vector 4",
}


def connect_by_name(builder: DiagramBuilder, source: System, sink: System) -> list[str]:
    """Connect every input of ``sink`` to the output of ``source`` with the same name (inputs
    already connected are left alone); returns the names connected."""
    connected = []
    for i in range(sink.num_input_ports()):
        port = sink.get_input_port(i)
        name = port.get_name()
        if source.HasOutputPort(name) and not builder.IsConnectedOrExported(port):
            builder.Connect(source.GetOutputPort(name), port)
            connected.append(name)
    return connected
