"""Benchmark of the MPVS solve: median / p95 per tick over consecutive warm-started closed-loop
solves, beside a machine baseline.

Runs the synthetic closed loop (drake_dock.control.synthetic_loop) from the standard start
(1.9 m in front of the station) and records every solve with N = 25:
* the RTI with the persistent OSQP workspace (the real-time path), the RTI with Drake's OSQP
  (set up again at every solve) and with Clarabel: >= 200 solves each;
* the full NLP with SNOPT and with Ipopt (fewer solves: they take seconds; 0 skips a stage).
Every stage reports wall and thread-CPU time per tick, the counted work (OSQP iterations, rho
updates, line-search rollouts) and the machine baseline (MACHINE_WORKLOAD timed just before and
after the stage): the ratio median / baseline compares runs on differently loaded machines.

``--before REV`` compares the default RTI path of this tree with the package at git revision REV
(exported with ``git archive`` into a temporary directory): rounds alternate old and new, each a
fresh subprocess that times the closed loop and the baseline (only API both trees share).
``--calibrate`` fits :class:`drake_dock.control.mpvs_rti.TickCosts` to the thread CPU time of the
workspace ticks (non-negative least squares on relative error) and prints the fit's quality.

    nice -n 19 .venv/bin/python scripts/bench_mpvs.py [--out DIR] [--rti-solves 300]
        [--clarabel-solves 200] [--snopt-solves 30] [--ipopt-solves 3]
    nice -n 19 .venv/bin/python scripts/bench_mpvs.py --before 3c72244 [--rounds 3]
    nice -n 19 .venv/bin/python scripts/bench_mpvs.py --calibrate [--episodes 3] [--solver daqp]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# drake_dock before numpy: importing it makes BLAS single-threaded, which only works before
# numpy loads BLAS (the controller's runs are single-threaded).
import drake_dock  # isort: skip
import numpy as np

from drake_dock.config.control import ControlConfig
from drake_dock.control.mpvs_policy import MpvsPolicy
from drake_dock.control.mpvs_rti import MpvsRti
from drake_dock.control.synthetic_loop import run_synthetic_docking
from drake_dock.vehicle.dynamics import VehicleParams

# (Only names every revision has are imported above: the --worker mode loads this file in older
# trees.)
K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
ROOT = Path(__file__).resolve().parents[1]
# The machine baseline: ten products of two 200 x 200 matrices (single-threaded BLAS).
MACHINE_WORKLOAD = "10 x (200x200 @ 200x200)"


def machine_baseline_ms(repeats: int = 30) -> float:
    """Median wall time [ms] of MACHINE_WORKLOAD."""
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((200, 200)), rng.standard_normal((200, 200))
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(10):
            a @ b
        samples.append((time.perf_counter() - start) * 1e3)
    return float(np.median(samples))


class _TimedRti(MpvsRti):
    """MpvsRti that keeps each tick's time breakdown, thread CPU time and counted work."""

    def __init__(self, *args, **kw):
        # Imported here, not at the top: the --worker mode loads this file in older trees.
        from drake_dock.control.mpvs_rti import estimated_runtime_s

        self._estimate = estimated_runtime_s
        self.ticks = []
        super().__init__(*args, **kw)
        self.ticks.clear()  # drop the warm-up solve

    def solve(self, data, U_guess):
        cpu = time.thread_time()
        sol = super().solve(data, U_guess)
        cpu = time.thread_time() - cpu
        self.ticks.append(
            {
                **self.last_timing,
                "linearize": self.last_linearize_ms,
                "cpu_ms": cpu * 1e3,
                "wall_ms": sol.solve_time_ms,
                "qp_iterations": sol.qp_iterations,
                "qp_rho_updates": sol.qp_rho_updates,
                "rollouts": sol.rollouts,
                "estimated_ms": self._estimate(sol) * 1e3,
                "step_size": self.last_step_size,
                "success": sol.success,
            }
        )
        return sol


def _stats(ms):
    ms = np.asarray(ms, dtype=float)
    return {
        "median_ms": float(np.median(ms)),
        "p95_ms": float(np.percentile(ms, 95)),
        "n": int(ms.size),
    }


def bench_rti(solver: str, n_solves: int, cfg: ControlConfig, interface: str | None = None):
    vehicle = VehicleParams()
    baseline_before = machine_baseline_ms()
    rti = _TimedRti(cfg, vehicle, K, solver=solver, interface=interface)
    policy = MpvsPolicy(cfg, vehicle, K, solver=rti)
    results = []
    while len(rti.ticks) < n_solves:
        results.append(run_synthetic_docking("softmax", control=cfg, policy=policy, max_time_s=60))
        policy.reset()
    ticks = rti.ticks[:n_solves]
    out = _stats([t["wall_ms"] for t in ticks])
    out["cpu"] = _stats([t["cpu_ms"] for t in ticks])
    out["machine_baseline_ms"] = [baseline_before, machine_baseline_ms()]
    out["median_over_baseline"] = out["median_ms"] / float(np.mean(out["machine_baseline_ms"]))
    keys = ("linearize_update", "solver", "line_search", "linearize")
    out["breakdown_median_ms"] = {k: float(np.median([t[k] for t in ticks])) for k in keys}
    for key in ("qp_iterations", "qp_rho_updates", "rollouts"):
        values = np.array([t[key] for t in ticks], dtype=float)
        out[key] = {
            "median": float(np.median(values)),
            "mean": float(values.mean()),
            "p95": float(np.percentile(values, 95)),
            "max": float(values.max()),
        }
    out["full_step_fraction"] = float(np.mean([t["step_size"] == 1.0 for t in ticks]))
    out["failed_solves"] = int(sum(not t["success"] for t in ticks))
    out["episodes_docked"] = int(sum(r.success for r in results))
    out["docking_duration_s"] = float(results[0].docking_duration_s)
    return out


def bench_nlp(solver: str, n_solves: int, cfg: ControlConfig):
    # Imported here: only the NLP stages build the NLP.
    from drake_dock.control.mpvs_nlp import MpvsNlp

    cfg = dataclasses.replace(cfg, formulation="nlp", solver=solver, max_solve_time_s=1e9)
    vehicle = VehicleParams()
    nlp = MpvsNlp(cfg, vehicle, K, solver=solver, tolerance=1e-5)
    policy = MpvsPolicy(cfg, vehicle, K, solver=nlp)
    # The closed loop runs until n_solves solves are done (max_time_s from the tick count).
    ticks = n_solves + 1
    r = run_synthetic_docking(
        "softmax", control=cfg, policy=policy, max_time_s=ticks * cfg.period_s
    )
    return _stats(r.solve_ms[:n_solves])


# --- before / after ------------------------------------------------------------------------
def worker(n_solves: int) -> dict:
    """One round of the A/B comparison, in whichever drake_dock PYTHONPATH selects: the default
    controller (MpvsPolicy's own solver) over the closed loop, and the machine baseline. Uses
    only API every revision has."""
    cfg = ControlConfig()
    vehicle = VehicleParams()
    baseline_before = machine_baseline_ms()
    policy = MpvsPolicy(cfg, vehicle, K)
    solve = policy.solver.solve
    cpu_ms = []

    def timed(data, U_guess):
        start = time.thread_time()
        sol = solve(data, U_guess)
        cpu_ms.append((time.thread_time() - start) * 1e3)
        return sol

    policy.solver.solve = timed
    wall_ms, docked, duration = [], [], []
    while len(wall_ms) < n_solves:
        r = run_synthetic_docking("softmax", control=cfg, policy=policy, max_time_s=60.0)
        policy.reset()
        wall_ms.extend(r.solve_ms.tolist())
        docked.append(bool(r.success))
        duration.append(float(r.docking_duration_s))
    return {
        "package": drake_dock.__file__,
        "wall": _stats(wall_ms[:n_solves]),
        "cpu": _stats(cpu_ms[:n_solves]),
        "machine_baseline_ms": [baseline_before, machine_baseline_ms()],
        "docked": docked,
        "docking_duration_s": duration,
    }


def _run_worker(tree: Path, n_solves: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "OPENBLAS_NUM_THREADS": "1"}
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", str(n_solves)]
    run = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if run.returncode != 0:
        raise RuntimeError(f"the worker in {tree} failed:\n{run.stderr}")
    return json.loads(run.stdout.strip().splitlines()[-1])


def before_after(rev: str, rounds: int, n_solves: int) -> dict:
    rows = {"before": [], "after": []}
    with tempfile.TemporaryDirectory(prefix="bench_mpvs_") as tmp:
        archive = subprocess.run(
            ["git", "-C", str(ROOT), "archive", rev, "drake_dock"], check=True, capture_output=True
        ).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        for _ in range(rounds):
            for name, tree in (("before", Path(tmp)), ("after", ROOT)):
                row = _run_worker(tree, n_solves)
                rows[name].append(row)
                base = float(np.mean(row["machine_baseline_ms"]))
                print(
                    f"{name:6s} wall median {row['wall']['median_ms']:6.2f} p95 "
                    f"{row['wall']['p95_ms']:6.2f} ms | cpu median {row['cpu']['median_ms']:6.2f} "
                    f"p95 {row['cpu']['p95_ms']:6.2f} ms | baseline {base:5.2f} ms | "
                    f"median/baseline {row['wall']['median_ms'] / base:5.3f} | "
                    f"docked {row['docked']} {row['docking_duration_s']}",
                    flush=True,
                )
    summary = {}
    for name, rs in rows.items():
        summary[name] = {
            key: float(np.median([r[a][b] for r in rs]))
            for key, a, b in (
                ("wall_median_ms", "wall", "median_ms"),
                ("wall_p95_ms", "wall", "p95_ms"),
                ("cpu_median_ms", "cpu", "median_ms"),
                ("cpu_p95_ms", "cpu", "p95_ms"),
            )
        }
        summary[name]["machine_baseline_ms"] = float(
            np.median([np.mean(r["machine_baseline_ms"]) for r in rs])
        )
    return {"revision": rev, "rounds": rows, "summary": summary, "workload": MACHINE_WORKLOAD}


# --- calibration ----------------------------------------------------------------------------
def calibrate(episodes: int, solver: str = "osqp"):
    # Imported here: scipy.optimize only for --calibrate; TickCosts not at the top because the
    # --worker mode loads this file in older trees.
    from scipy.optimize import nnls

    from drake_dock.control.mpvs_rti import TickCosts

    cfg = dataclasses.replace(ControlConfig(), solver=solver)
    vehicle = VehicleParams()
    rti = _TimedRti(cfg, vehicle, K)
    policy = MpvsPolicy(cfg, vehicle, K, solver=rti)
    for _ in range(episodes):
        run_synthetic_docking("softmax", control=cfg, policy=policy, max_time_s=60.0)
        policy.reset()
    ticks = rti.ticks
    cpu = np.array([t["cpu_ms"] for t in ticks]) * 1e-3
    X = np.array([[1.0, t["qp_iterations"], t["qp_rho_updates"], t["rollouts"]] for t in ticks])
    coef, _ = nnls(X / cpu[:, None], np.ones(len(cpu)))  # relative error
    costs = TickCosts(*(float(c) for c in coef))
    ratio = X @ coef / cpu
    print(f"{len(ticks)} ticks; {costs}")
    print(
        "estimate / CPU time: 5 % {:.2f}, median {:.2f}, 95 % {:.2f}".format(
            *np.percentile(ratio, [5, 50, 95])
        )
    )
    return costs


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--rti-solves", type=int, default=300)
    parser.add_argument("--clarabel-solves", type=int, default=200)
    parser.add_argument("--snopt-solves", type=int, default=30)
    parser.add_argument("--ipopt-solves", type=int, default=3)
    parser.add_argument("--before", metavar="REV", help="compare with the package at REV")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--calibrate", action="store_true")
    parser.add_argument(
        "--solver", default="osqp", help="--calibrate: the workspace solver (osqp, daqp)"
    )
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker is not None:
        print(json.dumps(worker(args.worker)))
        return
    if args.calibrate:
        calibrate(args.episodes, args.solver)
        return
    cfg = ControlConfig()
    assert cfg.horizon_steps == 25
    if args.before:
        report = before_after(args.before, args.rounds, args.rti_solves)
        print(json.dumps(report["summary"], indent=2))
        name = "bench_mpvs_before_after.json"
    else:
        report = {"horizon_steps": cfg.horizon_steps, "workload": MACHINE_WORKLOAD, "stages": {}}
        jobs = [
            ("rti_osqp", args.rti_solves, lambda n: bench_rti("osqp", n, cfg)),
            ("rti_osqp_drake", args.rti_solves, lambda n: bench_rti("osqp", n, cfg, "drake")),
            ("rti_clarabel", args.clarabel_solves, lambda n: bench_rti("clarabel", n, cfg)),
            ("nlp_snopt", args.snopt_solves, lambda n: bench_nlp("snopt", n, cfg)),
            ("nlp_ipopt", args.ipopt_solves, lambda n: bench_nlp("ipopt", n, cfg)),
        ]
        for name, n, job in jobs:
            if n <= 0:
                continue
            t0 = time.perf_counter()
            stats = job(n)
            stats["wall_s"] = time.perf_counter() - t0
            report["stages"][name] = stats
            print(
                f"{name:14s} median {stats['median_ms']:9.2f} ms  p95 {stats['p95_ms']:9.2f} ms"
                f"  n {stats['n']}",
                flush=True,
            )
        print(json.dumps(report, indent=2))
        name = "bench_mpvs.json"
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / name).write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
