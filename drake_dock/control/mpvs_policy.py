"""One control tick of the MPVS controller, independent of Drake's systems framework: the logic the
``MpvsController`` LeafSystem and the synthetic closed loop share.

Per tick: in ABORT / DOCKED the command is zero. Otherwise the OCP data are assembled and the
solver (RTI by default, or the full NLP) runs from the shifted previous plan; a failed, non-finite
or over-time solve falls back to that shifted plan. The command is always finite and in [-1, 1].

* ALIGN and DOCK need the station pose estimate: measured features where valid, the projection of
  the fiducials from the estimate where not, and the FOV constraint (5.5) on the station.
* SEARCH, BRAKE and RETREAT fly to the supervisor's reference on odometry alone (PBVS weights,
  w_s = 0; the feature part of the state is a placeholder at s*), with the FOV constraint on
  the station only in RETREAT and only while an estimate exists.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from drake_dock.config.control import ControlConfig
from drake_dock.config.options import FORMULATIONS, NLP_SOLVERS
from drake_dock.control.feature_dynamics import (
    NU,
    augmented_state,
    desired_features_px,
    features_with_fallback,
    fiducials_W,
    rk4_rollout_fast,
)
from drake_dock.control.mpvs_nlp import MpvsNlp
from drake_dock.control.mpvs_rti import MpvsRti, estimated_runtime_s, shift_plan
from drake_dock.control.ocp import NonFiniteError, OcpData, fov_cone
from drake_dock.control.supervisor_logic import CONTROLLED_PHASES, VISUAL_PHASES, Phase
from drake_dock.station.geometry import docked_robot_pose_W
from drake_dock.vehicle.dynamics import VehicleParams

STATUS_OK = 0
STATUS_SOLVER_FAILED = 1
STATUS_OVER_TIME = 2
STATUS_BAD_INPUT = 3
STATUS_IDLE = 4  # phase without control (zero thrust)

_log = logging.getLogger(__name__)
# A persistent bad input is logged again after this long [s] (simulated or wall time).
_REPEAT_WARNING_S = 5.0


@dataclass
class ControlOutput:
    u: np.ndarray  # (4,) in [-1, 1]
    Z_pred: np.ndarray  # (N+1, 18) predicted augmented trajectory
    U_plan: np.ndarray  # (N, 4)
    solve_time_ms: float
    status: int
    consecutive_failures: int
    fov_slack: float
    # What made this tick fail ("" when it did not): the input or OCP quantity that was not finite.
    bad_input: str = ""


def first_non_finite_input(x6, station_xy_yaw, s_px, depths, valid, weights, reference):
    """The name of the first controller input holding a NaN or infinity, or None.

    Features and depths count only where they are flagged valid (the others are replaced by the
    projection from the pose estimate); a missing station estimate (None) is not an error here.
    """
    valid = np.asarray(valid, dtype=bool).reshape(-1)
    s = np.asarray(s_px, dtype=float).reshape(-1, 2)
    Z = np.asarray(depths, dtype=float).reshape(-1)
    checks = (
        ("robot_state", np.asarray(x6, dtype=float)),
        ("station_pose", np.zeros(3) if station_xy_yaw is None else station_xy_yaw),
        ("features_px", s[valid]),
        ("depths", Z[valid]),
        ("weights", np.asarray(weights, dtype=float)),
        ("reference", np.asarray(reference, dtype=float)),
    )
    for name, values in checks:
        if not np.all(np.isfinite(values)):
            return name
    return None


def wall_clock_runtime_s(sol) -> float:
    """A solve's runtime as measured [s] (hardware runs: the real time is what counts)."""
    return sol.solve_time_ms / 1e3


# A control tick's runtime on the calibration machine when the solver reports no counted work
# (the full NLP: SNOPT and Ipopt report no iterations through Drake) [s]: the median tick of the
# Drake-OSQP path in ``scripts/bench_mpvs.py`` there.
NOMINAL_TICK_S = 0.008


def counted_runtime_s(sol) -> float:
    """A solve's runtime estimated from its counted work (:func:`mpvs_rti.estimated_runtime_s`:
    QP iterations, rho updates, rollouts) when the solver counted it, else the nominal tick
    [s]: the same on any machine, under any load."""
    if getattr(sol, "tick_costs", None) is not None:
        return float(estimated_runtime_s(sol))
    return NOMINAL_TICK_S


class MpvsPolicy:
    """Stateful MPVS tick: warm start, failure count, fallbacks.

    ``runtime_s(sol)`` is what a solve cost, for the over-time check (``max_solve_time_s``): the
    wall clock on hardware (default), counted work in simulation, where no wall-clock time may
    decide anything. ``last_runtime_s`` holds it for the latest solve.
    """

    def __init__(
        self,
        cfg: ControlConfig,
        vehicle: VehicleParams,
        K: np.ndarray,
        solver=None,
        runtime_s=wall_clock_runtime_s,
    ):
        self.cfg, self.vehicle, self.K = cfg, vehicle, np.asarray(K, dtype=float)
        self.N = int(cfg.horizon_steps)
        if cfg.formulation not in FORMULATIONS:
            raise ValueError(f"unknown formulation {cfg.formulation!r}; choose rti or nlp")
        if solver is not None:
            self.solver = solver
        elif cfg.formulation == "nlp":
            if cfg.solver not in NLP_SOLVERS:
                raise ValueError(f"the full NLP needs snopt or ipopt, not {cfg.solver!r}")
            self.solver = MpvsNlp(cfg, vehicle, K, solver=cfg.solver)
        else:
            self.solver = MpvsRti(cfg, vehicle, K)
        self.s_star = desired_features_px(self.K)
        self.runtime_s = runtime_s
        self.last_runtime_s = 0.0
        # Bounds of the pair commands (4 each; None: [-1, 1]), set around a failed thruster.
        self.u_lower: np.ndarray | None = None
        self.u_upper: np.ndarray | None = None
        self.reset()

    def reset(self):
        self.U_prev = np.zeros((self.N, NU))
        self.last_time = None
        self.failures = 0
        self._last_warning = ("", -np.inf)

    def _warn(self, t: float, phase: int, what: str) -> None:
        """Log a failed tick's bad input: once when it appears, then every _REPEAT_WARNING_S."""
        last_what, last_t = self._last_warning
        if what != last_what or t - last_t >= _REPEAT_WARNING_S:
            _log.warning(
                "MPVS tick at t=%.2f s (phase %s) failed: %s", t, Phase(int(phase)).name, what
            )
            self._last_warning = (what, t)

    def _idle(self, z0, status):
        self.U_prev = np.zeros((self.N, NU))
        self.last_time = None
        Z = rk4_rollout_fast(
            z0,
            self.U_prev,
            self.cfg.horizon_step_s,
            self.vehicle,
            self.K,
            self.cfg.propagate_depths,
            jacobians=False,
        )
        return ControlOutput(np.zeros(NU), Z, self.U_prev.copy(), 0.0, status, self.failures, 0.0)

    def step(self, t, x6, station_xy_yaw, s_px, depths, valid, weights, reference, phase):
        cfg = self.cfg
        x6 = np.asarray(x6, dtype=float)
        phase = Phase(int(phase))
        controlling = phase in CONTROLLED_PHASES
        visual = phase in VISUAL_PHASES
        bad = first_non_finite_input(x6, station_xy_yaw, s_px, depths, valid, weights, reference)
        if bad is not None or (visual and station_xy_yaw is None):
            z0 = np.zeros(18)
            if np.all(np.isfinite(x6)):
                z0 = augmented_state(x6, np.zeros(8), np.ones(4))
            what = f"input {bad} is not finite" if bad else "no station pose estimate"
            if bad is not None:
                self._warn(t, phase, what)
            if controlling:
                self.failures += 1
                return self._fallback(t, z0, STATUS_BAD_INPUT, bad_input=what)
            return self._idle(z0, STATUS_IDLE)
        if visual:
            s, Z = features_with_fallback(x6, station_xy_yaw, s_px, depths, valid, self.K)
        else:  # no features in the cost (w_s = 0): s* at a nominal depth as a placeholder
            s, Z = self.s_star.reshape(-1), np.ones(4)
        z0 = augmented_state(x6, s, Z)
        if not controlling:
            return self._idle(z0, STATUS_IDLE)
        w_p, w_s = 1.0, 0.0  # PBVS outside DOCK
        if phase == Phase.DOCK:
            w_p, w_s = float(np.clip(weights[0], 0, 1)), float(np.clip(weights[1], 0, 1))
        target = None
        if station_xy_yaw is not None and (visual or phase == Phase.RETREAT):
            target = fiducials_W(station_xy_yaw)[:, :2].mean(axis=0)
        max_speed = None
        if phase == Phase.DOCK and cfg.approach_speed_gain_per_s > 0:
            # Slow down near the station: |v| <= gain * distance to the docked pose (>= a floor).
            dist = float(np.hypot(*(x6[:2] - docked_robot_pose_W(station_xy_yaw)[:2])))
            max_speed = float(
                np.clip(
                    cfg.approach_speed_gain_per_s * dist,
                    cfg.approach_min_speed_m_s,
                    cfg.max_speed_m_s,
                )
            )
        detected = np.asarray(valid, dtype=bool).reshape(4)
        data = OcpData(
            max_speed=max_speed,
            # The cost uses the detected fiducials only (three suffice for DOCK).
            feature_mask=detected if visual and 0 < detected.sum() < 4 else None,
            z0=z0,
            reference=np.asarray(reference, dtype=float),
            s_star=self.s_star,
            w_p=w_p,
            w_s=w_s,
            fov_target_xy=target,
            u_lower=self.u_lower,
            u_upper=self.u_upper,
        )
        guess = self._shifted(t)
        self.last_runtime_s = 0.0
        try:
            sol = self.solver.solve(data, guess)
        except NonFiniteError as error:  # raised before any number reaches the solver
            self._warn(t, phase, str(error))
            self.failures += 1
            return self._fallback(t, z0, STATUS_BAD_INPUT, None, data, bad_input=str(error))
        except (RuntimeError, ValueError, FloatingPointError):
            sol = None
        if sol is not None:
            self.last_runtime_s = self.runtime_s(sol)
        if sol is None or not sol.success or not np.all(np.isfinite(sol.U)):
            self._warn(t, phase, f"solver failed ({sol.solver_status if sol else 'exception'})")
            self.failures += 1
            return self._fallback(t, z0, STATUS_SOLVER_FAILED, sol, data)
        if self.last_runtime_s > cfg.max_solve_time_s:
            self._warn(t, phase, f"solve over time ({sol.solve_time_ms:.0f} ms)")
            self.failures += 1
            return self._fallback(t, z0, STATUS_OVER_TIME, sol, data)
        self.failures = 0
        self.U_prev, self.last_time = sol.U.copy(), t
        g0 = 0.0
        if target is not None:
            g0, _ = fov_cone(x6, target, np.radians(cfg.fov_half_angle_deg))
        return ControlOutput(
            np.clip(sol.U[0], -1, 1),
            sol.Z,
            sol.U.copy(),
            sol.solve_time_ms,
            STATUS_OK,
            0,
            float(max(g0, 0.0)),
        )

    def _shifted(self, t):
        if self.last_time is None:
            return self.U_prev.copy()
        return shift_plan(self.U_prev, t - self.last_time, self.cfg.horizon_step_s)

    def _fallback(self, t, z0, status, sol=None, data=None, bad_input: str = ""):
        U = np.nan_to_num(np.clip(self._shifted(t), -1.0, 1.0))
        self.U_prev, self.last_time = U, t
        Z = rk4_rollout_fast(
            z0,
            U,
            self.cfg.horizon_step_s,
            self.vehicle,
            self.K,
            self.cfg.propagate_depths,
            jacobians=False,
        )
        ms = sol.solve_time_ms if sol is not None else 0.0
        slack = 0.0
        if data is not None and data.fov_target_xy is not None:
            g0, _ = fov_cone(z0[:6], data.fov_target_xy, np.radians(self.cfg.fov_half_angle_deg))
            slack = float(max(g0, 0.0))
        return ControlOutput(
            U[0].copy(), np.nan_to_num(Z), U.copy(), ms, status, self.failures, slack, bad_input
        )
