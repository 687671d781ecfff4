"""The planning layer's entry points: one plan (GA, PSO or exact), and the Table 5 study.

``plan`` runs the chosen method in paper mode (one optimisation per joint, then the
paper's Step 8: each segment time is the maximum over the joints) or synchronised
mode (one optimisation over the shared times with every joint's limits), and always
reports the result's exact peaks, feasibility and gap to the exact optimum.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from flexctl import paper
from flexctl.core.poly353 import Trajectory353
from flexctl.planning.exact import ExactResult, exact_optimum
from flexctl.planning.problem import Evaluation, PlanningProblem, ProblemBatch
from flexctl.planning.search import GA_PRESETS, GASettings, PSOSettings, SearchResult, run_ga, run_pso

__all__ = ["PlanSettings", "PlanResult", "plan", "StudyRun", "StudyResult", "table5_study", "paper_times"]

METHODS = ("ga", "pso", "exact")
MODES = ("paper", "sync")


@dataclass(frozen=True)
class PlanSettings:
    """Method (``ga``, ``pso``, ``exact``), mode (``paper``, ``sync``), seed and optimiser settings."""

    method: str = "ga"
    mode: str = "sync"
    seed: int = 0
    ga: GASettings = field(default_factory=lambda: GA_PRESETS["default"])
    pso: PSOSettings = field(default_factory=PSOSettings)
    ga_preset: str = "default"

    def to_dict(self) -> dict:
        return {"method": self.method, "mode": self.mode, "seed": self.seed, "ga_preset": self.ga_preset,
                "ga": self.ga.to_dict(), "pso": self.pso.to_dict()}


@dataclass
class PlanResult:
    """A planned 3-5-3: times, exact evaluation, optimum and convergence.

    ``history_total_s`` is the best total time per generation/iteration (nan until a
    feasible individual exists; in paper mode the Step-8 combination of each joint's
    best, which need not be feasible, is reported as is).
    """

    settings: PlanSettings
    problem: PlanningProblem
    times_s: np.ndarray
    evaluation: Evaluation
    optimum: ExactResult
    runtime_s: float
    history_total_s: list[float] = field(default_factory=list)
    per_joint_times_s: list[list[float]] | None = None
    evaluations: int = 0

    @property
    def total_time_s(self) -> float:
        return float(np.sum(self.times_s))

    @property
    def feasible(self) -> bool:
        return self.evaluation.feasible

    @property
    def gap_to_optimum_pct(self) -> float:
        return 100.0 * (self.total_time_s - self.optimum.total_time_s) / self.optimum.total_time_s

    def trajectory(self) -> Trajectory353:
        return Trajectory353(self.problem.waypoints_rad, self.times_s)

    def to_dict(self) -> dict:
        ev = self.evaluation.to_dict()
        return {
            "method": self.settings.method,
            "mode": self.settings.mode,
            "seed": self.settings.seed,
            "times_s": self.times_s.tolist(),
            "total_time_s": self.total_time_s,
            "feasible": self.feasible,
            "reason": self.evaluation.reason,
            "peak_velocity_rad_s": ev["peak_velocity_rad_s"],
            "peak_acceleration_rad_s2": ev["peak_acceleration_rad_s2"],
            "peak_jerk_rad_s3": ev["peak_jerk_rad_s3"],
            "peak_velocity_per_segment_rad_s": ev["peak_velocity_per_segment_rad_s"],
            "required_scale": self.evaluation.required_scale,
            "optimum_total_time_s": self.optimum.total_time_s,
            "optimum_times_s": self.optimum.times_s.tolist(),
            "gap_to_optimum_pct": self.gap_to_optimum_pct,
            "runtime_s": self.runtime_s,
            "evaluations": self.evaluations,
            "history_best_total_s": self.history_total_s,
            "per_joint_times_s": self.per_joint_times_s,
            "waypoints_rad": self.problem.waypoints_rad.tolist(),
            "problem": self.problem.to_dict(),
            "settings": self.settings.to_dict(),
        }


def _history(res: SearchResult, mode: str) -> list[float]:
    if mode == "sync":
        return [None if not np.isfinite(x) else float(x) for x in res.history_total_s[:, 0]]
    return [float(np.sum(h.max(axis=0))) for h in res.history_times_s]  # Step 8 per generation


def plan(problem: PlanningProblem, settings: PlanSettings, rng: np.random.Generator | None = None,
         optimum: ExactResult | None = None, progress=None) -> PlanResult:
    """Plan ``problem`` with ``settings`` (``rng`` defaults to one seeded with ``settings.seed``).

    ``method="exact"`` with ``mode="paper"`` is Step 8 over each joint's own exact optimum
    (which need not be the synchronised optimum, nor feasible). ``progress(done, total)``
    is called once per generation/iteration.
    """
    if settings.method not in METHODS or settings.mode not in MODES:
        raise ValueError(f"method must be one of {METHODS} and mode one of {MODES}")
    rng = rng if rng is not None else np.random.default_rng(settings.seed)
    t0 = time.perf_counter()
    opt = optimum if optimum is not None else exact_optimum(problem)
    if settings.method == "exact":
        if settings.mode == "sync":
            return PlanResult(settings, problem, opt.times_s.copy(), opt.evaluation, opt,
                              time.perf_counter() - t0, [opt.total_time_s], None, opt.n_evaluations)
        per = [exact_optimum(problem.joint(j)) for j in range(problem.n_joints)]
        times = np.max([r.times_s for r in per], axis=0)  # Step 8
        return PlanResult(settings, problem, times, problem.evaluate(times), opt, time.perf_counter() - t0,
                          [float(times.sum())], [r.times_s.tolist() for r in per],
                          sum(r.n_evaluations for r in per))
    t1 = time.perf_counter()
    if settings.mode == "paper":  # paper 3.3: per joint (eq. 11-12), then Step 8
        batch = ProblemBatch([problem.joint(j) for j in range(problem.n_joints)])
    else:
        batch = ProblemBatch([problem])
    run = run_ga if settings.method == "ga" else run_pso
    res = run(batch, settings.ga if settings.method == "ga" else settings.pso, rng, progress)
    times = res.times_s.max(axis=0) if settings.mode == "paper" else res.times_s[0]
    per_joint = res.times_s.tolist() if settings.mode == "paper" else None
    return PlanResult(settings, problem, times, problem.evaluate(times), opt, time.perf_counter() - t1,
                      _history(res, settings.mode), per_joint, res.evaluations)


# -- Table 5 -----------------------------------------------------------------------------
@dataclass(frozen=True)
class StudyRun:
    """One run of the study."""

    label: str
    run: int
    seed: int
    total_time_s: float
    feasible: bool
    gap_to_optimum_pct: float
    runtime_s: float
    times_s: list[float]
    peak_velocity_max_rad_s: float
    history_best_total_s: list

    def to_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class StudyResult:
    """GA and PSO over seeds against the exact optimum and the paper's Table 5."""

    optimum: ExactResult
    runs: list[StudyRun]
    paper_times: dict
    configurations: dict

    def summary(self) -> dict:
        out = {}
        for label in self.configurations:
            rs = [r for r in self.runs if r.label == label]
            tot = np.array([r.total_time_s for r in rs])
            gaps = np.array([r.gap_to_optimum_pct for r in rs])
            rts = np.array([r.runtime_s for r in rs])
            out[label] = {"runs": len(rs), "feasible": int(sum(r.feasible for r in rs)),
                          "total_time_s": {"min": float(tot.min()), "mean": float(tot.mean()),
                                           "max": float(tot.max()), "std": float(tot.std())},
                          "gap_to_optimum_pct": {"min": float(gaps.min()), "mean": float(gaps.mean()),
                                                 "max": float(gaps.max())},
                          "runtime_mean_s": float(rts.mean()), "runtime_max_s": float(rts.max())}
        for key, vals in (("paper_table5_pso", paper.TABLE5_PSO_S), ("paper_table5_ga", paper.TABLE5_GA_S)):
            v = np.array(vals)
            out[key] = {"runs": len(v), "total_time_s": {"min": float(v.min()), "mean": float(v.mean()),
                                                         "max": float(v.max()), "std": float(v.std())},
                        "gap_to_optimum_pct": {
                            "min": float(100 * (v.min() / self.optimum.total_time_s - 1)),
                            "mean": float(100 * (v.mean() / self.optimum.total_time_s - 1)),
                            "max": float(100 * (v.max() / self.optimum.total_time_s - 1))}}
        return out

    def rows(self) -> tuple[list[str], list[list]]:
        """``study.csv``: one row per run, with the paper's Table 5 value of the same run number."""
        header = ["configuration", "run", "seed", "total_time_s", "feasible", "gap_to_optimum_pct", "runtime_s",
                  "t1_s", "t2_s", "t3_s", "peak_velocity_max_rad_s", "paper_table5_s"]
        refs = {"ga_paper": paper.TABLE5_GA_S, "pso_paper": paper.TABLE5_PSO_S}
        rows = []
        for r in self.runs:
            ref = refs.get(r.label)
            rows.append([r.label, r.run, r.seed, r.total_time_s, int(r.feasible), r.gap_to_optimum_pct,
                         r.runtime_s, *r.times_s, r.peak_velocity_max_rad_s,
                         ref[r.run - 1] if ref and r.run <= len(ref) else ""])
        return header, rows

    def to_dict(self) -> dict:
        return {"optimum": self.optimum.to_dict(), "configurations": self.configurations,
                "summary": self.summary(), "runs": [r.to_dict() for r in self.runs],
                "paper_times_evaluated": self.paper_times,
                "paper_table5_s": {"pso": list(paper.TABLE5_PSO_S), "ga": list(paper.TABLE5_GA_S)}}


def paper_times(problem: PlanningProblem) -> dict:
    """The paper's published GA and PSO times (section 5.1) evaluated exactly."""
    out = {}
    for name, t in (("ga", paper.GA_TIMES_S), ("pso", paper.PSO_TIMES_S)):
        ev = problem.evaluate(np.array(t))
        out[name] = {**ev.to_dict(), "respects_v_max": bool(np.all(ev.peak_velocity_rad_s <= problem.v_max_rad_s[:, None]))}
    return out


STUDY_CONFIGS = {
    "ga_paper": ("ga", "paper", "paper"),  # the paper's GA: its settings, per joint + Step 8
    "pso_paper": ("pso", "sync", "paper"),  # the paper's PSO settings (shared times)
    "ga_default": ("ga", "sync", "default"),  # this project's GA
}


def table5_study(problem: PlanningProblem, runs: int = 10, seed: int = 0,
                 progress=None) -> StudyResult:
    """Table 5: ``runs`` runs of each configuration of :data:`STUDY_CONFIGS`, seeds ``seed + i``."""
    opt = exact_optimum(problem)
    out: list[StudyRun] = []
    total = runs * len(STUDY_CONFIGS)
    done = 0
    for label, (method, mode, preset) in STUDY_CONFIGS.items():
        for i in range(runs):
            s = PlanSettings(method=method, mode=mode, seed=seed + i, ga=GA_PRESETS[preset], ga_preset=preset)
            r = plan(problem, s, optimum=opt)
            out.append(StudyRun(label, i + 1, seed + i, r.total_time_s, r.feasible, r.gap_to_optimum_pct,
                                r.runtime_s, r.times_s.tolist(), float(r.evaluation.peak_velocity_rad_s.max()),
                                r.history_total_s))
            done += 1
            if progress is not None:
                progress(done, total)
    configs = {k: {"method": m, "mode": md, "preset": p} for k, (m, md, p) in STUDY_CONFIGS.items()}
    return StudyResult(opt, out, paper_times(problem), configs)
