"""Step-response metrics of a bench run, per joint and per target segment.

Definitions (angles in deg, times in s from the segment start, i.e. the moment the
target changed). For segment ``k`` with target ``r``:

* ``y_start``: mean joint angle over the last ``final_window_s`` of the previous
  segment (the lead-in for the first); ``y_final``: the same over this segment.
* ``step_deg = y_final - y_start``; segments with ``|r - r_prev| < min_step_deg``
  get no rise/overshoot/settling (``None``), only the error terms.
* ``rise_time_s``: first 10 % to first 90 % crossing of ``step_deg``.
* ``overshoot_pct``: ``100 * max(0, max_t s (y(t) - y_final)) / |step_deg|`` with
  ``s = sign(step_deg)``: how far the joint went past **where it finally settled**
  (the textbook definition; a static offset is not overshoot). ``overshoot_past_target_deg``
  is the same peak measured from the target instead.
* ``settling_time_s``: time after which ``|y - y_final|`` stays within
  ``max(band_pct % of |step_deg|, band_min_deg)``; ``None`` if it never settles
  before the final window.
* ``steady_state_error_deg = y_final - r``.
* ``sse_deg2``: sum over the segment's samples of ``(y - r)^2`` (the SSE of docs/control.md
  on the bench's sample grid; depends on the number of samples, so compare runs of
  the same config only).

Only joints with a sensor have measured figures; for the others the same figures of the
servo model's estimate are reported apart (``estimated`` in :meth:`JointSummary.to_dict`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flexctl.hw.settings import MetricsSettings

__all__ = ["SegmentMetrics", "JointSummary", "step_metrics", "summarise"]


def _f(x) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


@dataclass(frozen=True)
class SegmentMetrics:
    """Metrics of one joint over one target segment (see module docstring)."""

    segment: int
    target_deg: float
    step_deg: float
    complete: bool
    rise_time_s: float | None
    overshoot_pct: float | None
    overshoot_past_target_deg: float | None
    settling_time_s: float | None
    steady_state_error_deg: float
    sse_deg2: float

    def to_dict(self) -> dict:
        return {k: (_f(v) if isinstance(v, float) else v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class JointSummary:
    """One joint over the run: its segments plus aggregates over the step segments."""

    joint: int
    measured: bool
    segments: list[SegmentMetrics] = field(default_factory=list)

    def _vals(self, name: str) -> list[float]:
        return [getattr(s, name) for s in self.segments if getattr(s, name) is not None]

    @property
    def overshoot_pct_max(self) -> float | None:
        v = self._vals("overshoot_pct")
        return max(v) if v else None

    @property
    def rise_time_s_mean(self) -> float | None:
        v = self._vals("rise_time_s")
        return float(np.mean(v)) if v else None

    @property
    def settling_time_s_max(self) -> float | None:
        steps = [s for s in self.segments if s.overshoot_pct is not None]
        if not steps:
            return None
        if any(s.settling_time_s is None for s in steps):
            return None
        return max(s.settling_time_s for s in steps)

    @property
    def steady_state_error_deg_max_abs(self) -> float | None:
        v = [abs(s.steady_state_error_deg) for s in self.segments if s.complete]
        return max(v) if v else None

    @property
    def sse_deg2(self) -> float:
        return float(sum(s.sse_deg2 for s in self.segments))

    def to_dict(self) -> dict:
        """The summary entry. A joint without a sensor has no measured errors: its error
        fields are ``None`` and the servo model's figures sit under ``estimated`` (what the
        model, driven with the pulses sent, predicts; its true error is unknown)."""
        figures = {
            "overshoot_pct_max": _f(self.overshoot_pct_max),
            "rise_time_s_mean": _f(self.rise_time_s_mean),
            "settling_time_s_max": _f(self.settling_time_s_max),
            "steady_state_error_deg_max_abs": _f(self.steady_state_error_deg_max_abs),
            "sse_deg2": self.sse_deg2,
            "segments": [s.to_dict() for s in self.segments],
        }
        if self.measured:
            return {"joint": self.joint, "measured": True, "source": "sensors", **figures}
        return {"joint": self.joint, "measured": False, "source": "servo model (no sensor)",
                **{k: ([] if k == "segments" else None) for k in figures},
                "estimated": figures}


def step_metrics(t: np.ndarray, y: np.ndarray, r: float, r_prev: float, y_start: float,
                 segment: int, cfg: MetricsSettings, complete: bool = True) -> SegmentMetrics:
    """Metrics of one segment (``t`` from the segment start, ``y`` in deg)."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    final = t >= t[-1] - cfg.final_window_s
    y_final = float(np.mean(y[final]))
    step = y_final - y_start
    sse = float(np.sum((y - r) ** 2))
    rise = ov = ov_t = settle = None
    if abs(r - r_prev) >= cfg.min_step_deg and abs(step) > 0.0 and complete:
        s = np.sign(step)
        z = s * (y - y_start)
        a = abs(step)
        i10 = np.flatnonzero(z >= 0.1 * a)
        i90 = np.flatnonzero(z >= 0.9 * a)
        if i10.size and i90.size:
            rise = float(t[i90[0]] - t[i10[0]])
        ov = 100.0 * max(0.0, float(np.max(s * (y - y_final)))) / a
        ov_t = max(0.0, float(np.max(s * (y - r))))
        band = max(cfg.band_pct / 100.0 * a, cfg.band_min_deg)
        out = np.flatnonzero(np.abs(y - y_final) > band)
        if out.size == 0:
            settle = 0.0
        elif out[-1] + 1 < y.size and t[out[-1] + 1] < t[-1] - cfg.final_window_s:
            settle = float(t[out[-1] + 1])
    return SegmentMetrics(segment, float(r), float(step), complete, rise, ov, ov_t, settle,
                          y_final - float(r), sse)


def summarise(time_s: np.ndarray, segment: np.ndarray, target_deg: np.ndarray, q_deg: np.ndarray,
              measured: np.ndarray, cfg: MetricsSettings, completed: bool) -> list[JointSummary]:
    """Per-joint summaries from the logged series.

    Parameters
    ----------
    time_s : (n,) ; segment : (n,) int (0 = lead-in, 1.. = targets)
    target_deg, q_deg : (n, 6)
    measured : (6,) bool
    completed : bool
        False when the run stopped early: the last logged segment is then incomplete.
    """
    time_s = np.asarray(time_s, float)
    segment = np.asarray(segment, int)
    out = []
    for j in range(6):
        segs = []
        y_prev_final = None
        r_prev = None
        for k in range(0, int(segment.max(initial=0)) + 1):
            idx = np.flatnonzero(segment == k)
            if idx.size < 2:
                continue
            t = time_s[idx] - time_s[idx[0]]
            y = q_deg[idx, j]
            r = float(target_deg[idx[0], j])
            if k == 0 or y_prev_final is None:
                final = t >= t[-1] - cfg.final_window_s
                y_prev_final = float(np.mean(y[final]))
                r_prev = r
                continue
            complete = k < int(segment.max()) or completed
            m = step_metrics(t, y, r, r_prev, y_prev_final, k, cfg, complete=complete)
            segs.append(m)
            y_prev_final = m.step_deg + y_prev_final
            r_prev = r
        out.append(JointSummary(j + 1, bool(measured[j]), segs))
    return out
