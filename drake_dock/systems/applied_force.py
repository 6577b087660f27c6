"""The planar wrench on the free-flyer's base as the plant's applied-force input wants it."""

from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce


def applied_force(body_index, fx_W: float, fy_W: float, tau_z: float):
    """A map-frame force (fx_W, fy_W) [N] and yaw torque tau_z [N m] on the origin of body
    ``body_index``, as one ExternallyAppliedSpatialForce (the plant's input takes a list)."""
    applied = ExternallyAppliedSpatialForce()
    applied.body_index = body_index
    applied.F_Bq_W = SpatialForce([0.0, 0.0, tau_z, fx_W, fy_W, 0.0])
    return applied
