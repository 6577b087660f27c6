"""DockingContact: the funnel/probe contact of :mod:`drake_dock.station.contact` (seat, funnel
wall, optional magnet; what it does not model is listed there) as a planar wrench on the hull."""

from pydrake.systems.framework import LeafSystem

from drake_dock.sim.faults import of_kind, station_at
from drake_dock.station.contact import ContactParams, contact_wrench_W
from drake_dock.vehicle.dynamics import VehicleParams


class DockingContact(LeafSystem):
    """Contact of the robot's probe with the station's conical guide: the planar wrench (force
    and yaw torque about the body origin, the robot's centre) of
    :func:`drake_dock.station.contact.contact_wrench_W`.

    .. pydrake_system::

        name: DockingContact
        input_ports:
        - robot_state (6)
        output_ports:
        - planar_wrench_W (3: fx_W, fy_W [N] in the map, tau_z [N m] about the centre)

    ``faults``: the episode's DrawnFaults; a ``station_bump`` moves the station (and so the
    guide the probe meets) by its offset from its start on.
    """

    def __init__(
        self,
        station_xy_yaw,
        vehicle: VehicleParams,
        params: ContactParams | None = None,
        faults=(),
    ):
        super().__init__()
        self._station = tuple(float(v) for v in station_xy_yaw)
        self._bumps = of_kind(faults, "station_bump")
        self._vehicle = vehicle
        self._params = params or ContactParams()
        self._state = self.DeclareVectorInputPort("robot_state", 6)
        self.DeclareVectorOutputPort("planar_wrench_W", 3, self._calc)

    def _calc(self, context, output):
        station = self._station
        if self._bumps:
            station = station_at(self._bumps, station, context.get_time())
        output.SetFromVector(
            contact_wrench_W(self._state.Eval(context), station, self._vehicle, self._params)
        )
