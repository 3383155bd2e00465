"""Result files of ``camless robustness``: robustness.json, samples.csv and three figures.

* robustness.json: the operating point, the declared spread (with sources), the soft-landing rate
  with its 95 % interval, check pass rates, percentiles, the worst sample, the one-at-a-time table
  and the sensitivity indices (:func:`camless.robustness.montecarlo.summary`);
* samples.csv: one row per sample, its inputs (SI, unit in the column name) and figures;
* impact_histograms.png (seat and buffer impact velocities against their limits),
  landing_fan.png (lift and velocity of the first samples near the buffer and the seat),
  tornado.png (seat velocity with each input at its low and high bound; with the
  one-at-a-time runs only).

The folder is written by :func:`camless.io.results.write_result_dir`: whole or not at all.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from camless.io.results import json_safe, point_header
from camless.io.tables import csv_table
from camless.problem.parameters import DRIVE, Problem
from camless.problem.uncertainty import INPUTS
from camless.robustness.montecarlo import FIGURES, MonteCarlo, summary

_CHECK_SLUG = re.compile(r"[^a-z0-9]+")


def input_unit(name: str) -> str:
    """SI unit of an input's values in samples.csv."""
    unit = DRIVE[name][0] if name in DRIVE else INPUTS[name][0]
    return {"kelvin": "K"}.get(unit, unit)


def input_column(name: str) -> str:
    """samples.csv column of an input: name and unit (``E_c_Pa``, ``C_Nspm``, ``m_kg``)."""
    unit = input_unit(name)
    slug = unit.replace("*", "").replace("/", "p").replace("^", "").replace("(", "")
    slug = slug.replace(")", "")
    return f"{name}_{slug}" if slug else name


def check_column(name: str) -> str:
    return "ok_" + _CHECK_SLUG.sub("_", name.lower()).strip("_")


def samples_csv(mc: MonteCarlo) -> str:
    """One row per sample: index, inputs, figures, soft landing, every check (1 / 0)."""
    header = (
        ["sample"]
        + [input_column(k) for k in mc.names]
        + list(FIGURES)
        + ["soft_landing", "all_checks", "simulated"]
        + [check_column(c) for c in mc.check_names]
    )
    rows = []
    for k, (x, s) in enumerate(zip(mc.X, mc.samples)):
        checks = [int(s.checks.get(c, False)) for c in mc.check_names]
        all_ok = bool(s.checks) and all(s.checks.values())
        rows.append(
            [
                k,
                *map(float, x),
                *(s.figures[f] for f in FIGURES),
                int(s.soft),
                int(all_ok),
                int(s.simulated),
                *checks,
            ]
        )
    return csv_table(header, rows)


def report(prob: Problem, mc: MonteCarlo, **extra) -> dict:
    """robustness.json's content."""
    spread = {
        k: dict(
            spread=s.describe(),
            source=s.source,
            dist=s.dist,
            relative=s.relative,
            low=s.lo,
            high=s.hi,
            sigma=s.sigma,
            frequency_Hz=s.frequency,
            unit=input_unit(k),
            nominal=float(v),
        )
        for (k, s), v in zip(mc.spreads.items(), mc.nominal_row)
    }
    failed = [dict(sample=k, message=s.message) for k, s in enumerate(mc.samples) if s.message]
    out = dict(
        point_header(prob),
        **extra,
        spread=spread,
        **summary(mc),
        failed_samples=failed[:20],
    )
    return json_safe(out)


def result_files(prob: Problem, mc: MonteCarlo, title: str, **extra) -> dict:
    """The files of a robustness folder (name -> content or writer)."""
    rep = report(prob, mc, **extra)
    files = {
        "robustness.json": json.dumps(rep, indent=2, allow_nan=False) + "\n",
        "samples.csv": samples_csv(mc),
        "impact_histograms.png": lambda p: plot_histograms(p, prob, mc, rep, title),
        "landing_fan.png": lambda p: plot_fan(p, prob, mc, title),
    }
    if mc.oat:
        files["tornado.png"] = lambda p: plot_tornado(p, prob, rep, title)
    return files


def agg_figure(size):
    """A matplotlib figure on the Agg canvas (no display needed), laid out constrained."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def plot_histograms(path: Path, prob: Problem, mc: MonteCarlo, rep: dict, title: str) -> None:
    """Seat and buffer impact velocities of every sample against their limits."""
    sc = prob.scenario
    fig = agg_figure((10, 4.2))
    axes = fig.subplots(1, 2)
    sl = rep["soft_landing"]
    for ax, key, limit, label in (
        (axes[0], "seat_velocity_mps", sc.v_seat_max, "seat"),
        (axes[1], "buffer_velocity_mps", sc.v_buffer_max, "buffer"),
    ):
        v = np.array([s.figures[key] for s in mc.samples])
        ok = v[np.isfinite(v)]
        top = max(float(ok.max()) if ok.size else limit, 2 * limit)
        ax.hist(ok, bins=np.linspace(0.0, top, 41), color="tab:blue", alpha=0.8)
        ax.axvline(limit, color="tab:red", lw=2, label=f"limit {limit:g} m/s")
        ax.axvline(mc.nominal.figures[key], color="k", ls="--", lw=1, label="nominal drive")
        within = float(np.mean(ok <= limit)) if ok.size else 0.0
        ax.set(
            xlabel=f"{label} impact velocity [m/s]",
            ylabel="samples",
            title=f"{label}: {within:.1%} within the limit"
            + (f", {v.size - ok.size} not seated" if v.size - ok.size else ""),
        )
        ax.legend(fontsize=8)
    fig.suptitle(
        f"{title}\nsoft landing {sl['rate']:.1%} of {sl['n']} "
        f"(95 % CI {sl['low']:.1%} .. {sl['high']:.1%})",
        fontsize=10,
    )
    fig.savefig(path, format="png")


def plot_fan(path: Path, prob: Problem, mc: MonteCarlo, title: str, half_ms: float = 1.5) -> None:
    """Lift and velocity of the traced samples over +-half_ms around the nominal buffer arrival
    and seating."""
    fig = agg_figure((11, 7))
    axes = fig.subplots(2, 2, sharex="col")
    nom = mc.nominal
    t_seat = nom.figures["seating_s"]
    traces = [s.trace for s in mc.samples if s.trace is not None]
    t_n, y_n, v_n = nom.trace
    t_buf = (
        float(t_n[np.argmax(y_n >= prob.drive["y_max"] * (1 - 1e-6))])
        if np.any(y_n >= prob.drive["y_max"] * (1 - 1e-6))
        else float(t_n[np.argmax(y_n)])
    )
    centres = (("buffer arrival", t_buf), ("seating", t_seat if np.isfinite(t_seat) else t_n[-1]))
    for col, (name, tc) in enumerate(centres):
        for row, (k, unit, scale) in enumerate(((1, "lift [mm]", 1e3), (2, "velocity [m/s]", 1.0))):
            ax = axes[row, col]
            for tr in traces:
                m = np.abs(tr[0] - tc) <= half_ms * 1e-3
                ax.plot(
                    (tr[0][m] - tc) * 1e3, tr[k][m] * scale, color="tab:blue", alpha=0.25, lw=0.8
                )
            m = np.abs(t_n - tc) <= half_ms * 1e-3
            ax.plot(
                (t_n[m] - tc) * 1e3, nom.trace[k][m] * scale, color="k", lw=1.5, label="nominal"
            )
            ax.set_ylabel(unit)
            if row == 1:
                lim = prob.scenario.v_buffer_max if col == 0 else prob.scenario.v_seat_max
                ax.axhline(
                    lim if col == 0 else -lim, color="tab:red", ls=":", lw=1, label="impact limit"
                )
                ax.set_xlabel(f"time from the nominal {name} [ms]")
            ax.legend(fontsize=8)
    fig.suptitle(f"{title}\n{len(traces)} samples near the buffer and the seat", fontsize=10)
    fig.savefig(path, format="png")


def plot_tornado(path: Path, prob: Problem, rep: dict, title: str) -> None:
    """Seat impact velocity with each input at its low / high bound (one at a time)."""
    rows = rep["one_at_a_time"][:16][::-1]
    fig = agg_figure((9, 0.35 * len(rows) + 2))
    ax = fig.subplots()
    v0 = rep["nominal"]["figures"]["seat_velocity_mps"] or prob.scenario.v_seat_max
    seen = [r[f"{s}_seat_velocity_mps"] for r in rows for s in ("low", "high")]
    cap = 1.5 * max([v for v in seen if v is not None] + [2 * prob.scenario.v_seat_max, v0])
    for k, r in enumerate(rows):
        for side, colour in (("low", "tab:blue"), ("high", "tab:orange")):
            v = r[f"{side}_seat_velocity_mps"]
            v = cap if v is None else max(v, 1e-4)
            ax.barh(
                k,
                v - v0,
                left=v0,
                color=colour,
                alpha=0.6,
                height=0.7,
                label=f"{side} bound" if k == 0 else None,
            )
    ax.set_xscale("log")
    ax.set_yticks(range(len(rows)), [f"{r['input']} ({r['spread']})" for r in rows], fontsize=7)
    ax.axvline(v0, color="k", lw=1, label="nominal")
    ax.axvline(prob.scenario.v_seat_max, color="tab:red", ls="--", label="seat limit")
    ax.set_xlabel("seat impact velocity [m/s] (log scale; no seating drawn at the right edge)")
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(f"{title}\none input at a time at its bound", fontsize=10)
    fig.savefig(path, format="png")
