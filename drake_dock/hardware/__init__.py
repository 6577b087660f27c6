"""Hardware I/O: LCM and MAVLink systems that replace the simulated plant and renderer."""
