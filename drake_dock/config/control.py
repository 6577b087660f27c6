"""Configuration of the MPVS controller, weight scheduler and supervisor (thesis 5.3, Table 5.1)."""

from dataclasses import dataclass, field


@dataclass
class WeightingConfig:
    """Hybrid PBVS/IBVS weight scheduling, (5.12)-(5.17)."""

    # discrete (threshold switching, 2.1.3.1), ratio (5.16) or softmax (5.15).
    mode: str = "softmax"


@dataclass
class ControlConfig:
    """MPVS controller parameters. Every field: meaning and units."""

    # Control update period [s] (15 Hz default, >= 10 Hz).
    period_s: float = 1.0 / 15.0
    # Prediction horizon length N (Table 5.1: 25) and step [s] (5 s look-ahead).
    horizon_steps: int = 25
    horizon_step_s: float = 0.2
    # Solver of the real-time QP or the full NLP: osqp, clarabel, snopt, ipopt.
    solver: str = "osqp"
    extra: dict[str, float] = field(default_factory=dict)
