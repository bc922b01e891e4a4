"""``curiofly report GRID_DIR``: a grid's figures, rliable statistics, report.md and stats.json.

    curiofly report runs/smoke                    # writes runs/smoke/report/
    curiofly report /shared/paper --out docs/results/paper --reps 20000

Final scores are each finished run's final evaluation (success rate and mean return of the
deterministic policy on fresh episodes); the IQM of each arm with a 95 % stratified-bootstrap CI, the
probability that the target arm (``--target``; default 'ppo-hcm' where the grid has it, else the grid's
first arm, e.g. the whole preset of an ablation) beats each other arm on each score, performance
profiles of both scores, and IQM sample-efficiency curves of the training curves (success and return
per iteration). SPEC §9's five figures (`curiofly.report.figures`) and a table of every run.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from curiofly.cli_parser import OneLineErrorParser
from curiofly.report.collect import GridRuns, RunRecord, load_grid
from curiofly.report.figures import (
    CURVE_FIGURES,
    arm_colours,
    draw_curve_figure,
    draw_flights_figure,
    draw_visitation_figure,
    save_figure,
    style_steps_axis,
)
from curiofly.report.stats import (
    Estimate,
    iqm_with_ci,
    performance_profiles,
    probability_of_improvement,
    sample_efficiency,
)
from curiofly.train.checkpoint import atomic_write_text
from curiofly.viz.compare import smooth

__all__ = ["SCORES", "main", "write_report"]

SCORES = {"success": "success_rate", "return": "mean_return"}
"""Score name -> key of the final evaluation json."""
CURVE_SCORES = {"success": "episode/success", "return": "episode/return"}
"""Score name -> metrics.csv column of its training curve."""
CURVE_POINTS = 20
"""Points of training per sample-efficiency curve."""


def _scores(grid: GridRuns) -> dict[str, dict[str, np.ndarray]]:
    """score -> arm -> (finished runs,) final scores (arms without a finished run left out)."""
    out: dict[str, dict[str, np.ndarray]] = {s: {} for s in SCORES}
    for arm in grid.arms:
        runs = grid.finished(arm)
        for score, key in SCORES.items():
            values = np.array([r.final(key) for r in runs])
            values = values[np.isfinite(values)]
            if values.size:
                out[score][arm] = values
    return out


def _curves(grid: GridRuns, key: str, window: int) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """arm -> (K,) env steps and (runs, K) smoothed values of ``key`` at K points over the range every
    run of the arm has logged."""
    steps_out, values_out = {}, {}
    for arm, runs in grid.arms.items():
        curves = [r.curves for r in runs if r.curves is not None and key in r.curves.columns]
        if not curves:
            continue
        last = min(float(c.steps[-1]) for c in curves)
        first = max(float(c.steps[0]) for c in curves)
        grid_steps = np.linspace(first, last, min(CURVE_POINTS, min(c.steps.size for c in curves)))
        rows = []
        for c in curves:
            y = smooth(c.columns[key], window)
            ok = np.isfinite(y)
            if not ok.any():
                break
            rows.append(np.interp(grid_steps, c.steps[ok], y[ok]))
        else:
            steps_out[arm], values_out[arm] = grid_steps, np.stack(rows)
    return steps_out, values_out


def _estimate(e: Estimate) -> dict[str, float]:
    return {"value": e.value, "ci_low": e.low, "ci_high": e.high}


def _readable(axes: Any) -> None:
    """rliable's plots hard-code xx-large fonts for posters; bring them to the report's size."""
    for ax in axes:
        ax.title.set_fontsize(11)
        ax.tick_params(labelsize=9)
        for text in ax.get_yticklabels():
            text.set_fontsize(10)
        ax.xaxis.label.set_fontsize(10)
        ax.yaxis.label.set_fontsize(10)


def _draw_stats(
    stats: dict[str, Any],
    scores: dict[str, dict[str, np.ndarray]],
    curves: dict[str, tuple[dict, dict, dict]],
    colours: dict[str, str],
    out_dir: Path,
    profiles: dict[str, tuple[np.ndarray, dict, dict]],
) -> list[Path]:
    """The rliable figures: IQM intervals, probability of improvement, profiles, sample efficiency."""
    import matplotlib.pyplot as plt
    from rliable import plot_utils

    paths: list[Path] = []
    arms = [a for a in colours if all(a in scores[s] for s in SCORES)]
    if arms:
        points = {a: np.array([stats["arms"][a][s]["iqm"]["value"] for s in SCORES]) for a in arms}
        cis = {a: np.array([[stats["arms"][a][s]["iqm"][b] for s in SCORES] for b in ("ci_low", "ci_high")])
               for a in arms}  # fmt: skip
        names = [f"IQM of final {s}" + (" rate" if s == "success" else "") for s in SCORES]
        label = {a: f"{a} (n={len(scores['success'][a])})" for a in arms}
        # The figure is row_height x arms tall: ~0.5 in per arm, 1.5 in for two.
        fig, axes = plot_utils.plot_interval_estimates(
            {label[a]: v for a, v in points.items()}, {label[a]: v for a, v in cis.items()},
            metric_names=names, algorithms=[label[a] for a in arms],
            colors={label[a]: colours[a] for a in arms}, xlabel="", subfigure_width=4.5,
            row_height=0.5 + 0.5 / len(arms), xlabel_y_coordinate=0.0,
        )  # fmt: skip
        _readable(np.atleast_1d(axes))
        caption_y = -0.5 / fig.get_figheight()  # half an inch below the axes, however many arms
        fig.text(0.4, caption_y, "bar: 95 % stratified-bootstrap CI; line: IQM over runs (final evaluation)",
                 ha="center", fontsize=9)  # fmt: skip
        paths += save_figure(fig, out_dir / "stats_iqm")
    poi = stats.get("probability_of_improvement", {})
    if poi.get("versus"):
        fig, axes = plt.subplots(1, len(SCORES), figsize=(4.6 * len(SCORES), 0.6 + 0.5 * len(poi["versus"])))
        for ax, score in zip(np.atleast_1d(axes), SCORES, strict=True):
            est = {f"{poi['target']},{o}": v[score]["value"] for o, v in poi["versus"].items()}
            ci = {f"{poi['target']},{o}": np.array([v[score]["ci_low"], v[score]["ci_high"]])
                  for o, v in poi["versus"].items()}  # fmt: skip
            pair_colours = [colours[k.split(",")[1]] for k in est]  # rliable indexes them by row
            plot_utils.plot_probability_of_improvement(
                est, ci, ax=ax, colors=pair_colours, xlabel=f"P(X > Y), final {score}",
                labelsize="medium", ticklabelsize="medium",
            )  # fmt: skip
            _readable(fig.axes)
            ax.set_title(f"final {score}: bar 95 % CI, line estimate", fontsize=10, pad=14)
        fig.tight_layout()
        paths += save_figure(fig, out_dir / "stats_probability_of_improvement")
    if profiles:
        fig, axes = plt.subplots(1, len(profiles), figsize=(5.5 * len(profiles), 4.0))
        for ax, (score, (taus, prof, cis_p)) in zip(np.atleast_1d(axes), profiles.items(), strict=True):
            labelled = {f"{a} (n={len(scores[score][a])})": v for a, v in prof.items()}
            plot_utils.plot_performance_profiles(
                labelled, taus, performance_profile_cis={f"{a} (n={len(scores[score][a])})": v
                                                         for a, v in cis_p.items()},
                ax=ax, colors={f"{a} (n={len(scores[score][a])})": colours[a] for a in prof},
                xlabel=f"final {score}" + (" rate (τ)" if score == "success" else " (τ)"),
                ylabel="fraction of runs with score > τ", labelsize="medium", ticklabelsize="medium",
            )  # fmt: skip
            ax.legend(fontsize=8)
        fig.suptitle("performance profiles of the final evaluation (95 % CI)", fontsize=10)
        fig.tight_layout()
        paths += save_figure(fig, out_dir / "stats_performance_profiles")
    if curves:
        fig, axes = plt.subplots(1, len(curves), figsize=(5.5 * len(curves), 4.0))
        for ax, (score, (steps, pts, cis_c)) in zip(np.atleast_1d(axes), curves.items(), strict=True):
            for arm in pts:
                x = steps[arm] / 1e6
                ax.plot(
                    x, pts[arm], color=colours[arm], lw=2, label=f"{arm} (n={stats['arms'][arm]['runs']})"
                )
                ax.fill_between(x, cis_c[arm][0], cis_c[arm][1], color=colours[arm], alpha=0.2)
            ylabel = f"IQM of {score} per iteration" + (
                " (fraction of episodes)" if score == "success" else ""
            )
            ax.set(xlabel="env steps (M)", ylabel=ylabel)
            style_steps_axis(ax)
            ax.legend(fontsize=8)
        fig.suptitle("sample efficiency: IQM over runs of the training curves, 95 % CI", fontsize=10)
        fig.tight_layout()
        paths += save_figure(fig, out_dir / "stats_sample_efficiency")
    return paths


def compute_stats(
    grid: GridRuns, target: str, reps: int, seed: int, window: int
) -> tuple[dict, Any, Any, Any]:
    """stats.json's content, and what the statistics figures draw (scores, curves, profiles)."""
    scores = _scores(grid)
    stats: dict[str, Any] = {
        "grid": grid.name,
        "method": "rliable 1.2: IQM (25 % trimmed mean) over runs, percentile stratified bootstrap",
        "confidence": 0.95,
        "reps": reps,
        "seed": seed,
        "scores": {s: f"final evaluation {k}" for s, k in SCORES.items()},
        "arms": {},
    }
    for arm, runs in grid.arms.items():
        entry: dict[str, Any] = {
            "runs": len(grid.finished(arm)),
            "seeds": [r.seed for r in grid.finished(arm)],
            "unfinished_seeds": [r.seed for r in runs if not r.finished],
        }
        for score in SCORES:
            if arm in scores[score]:
                est = iqm_with_ci({arm: scores[score][arm]}, reps, seed)[arm]
                values = scores[score][arm]
                entry[score] = {"iqm": _estimate(est), "mean": float(values.mean()),
                                "min": float(values.min()),
                                "max": float(values.max())}  # fmt: skip
        stats["arms"][arm] = entry
    versus: dict[str, dict[str, Any]] = {}
    if all(target in scores[s] for s in SCORES):
        for score in SCORES:
            for other, est in probability_of_improvement(scores[score], target, reps, seed).items():
                versus.setdefault(other, {})[score] = _estimate(est)
    stats["probability_of_improvement"] = {"target": target, "versus": versus}
    profiles = {}
    for score in SCORES:
        if not scores[score]:
            continue
        if score == "success":
            taus = np.linspace(0.0, 1.0, 41)
        else:
            allv = np.concatenate(list(scores[score].values()))
            taus = np.linspace(float(allv.min()), float(allv.max()), 41) if np.ptp(allv) > 0 else allv[:1]
        prof, cis = performance_profiles(scores[score], taus, reps, seed)
        profiles[score] = (taus, prof, cis)
    curves = {}
    for score, key in CURVE_SCORES.items():
        steps, curve_values = _curves(grid, key, window)
        if curve_values:
            pts, cis_c = sample_efficiency(curve_values, reps, seed)
            curves[score] = (steps, pts, cis_c)
            for arm in pts:
                stats["arms"][arm].setdefault("sample_efficiency", {})[score] = {
                    "env_steps": steps[arm].tolist(), "iqm": pts[arm].tolist(),
                    "ci_low": cis_c[arm][0].tolist(), "ci_high": cis_c[arm][1].tolist(),
                }  # fmt: skip
    stats["runs"] = [_run_row(r) for runs in grid.arms.values() for r in runs]
    return stats, scores, curves, profiles


def _run_row(r: RunRecord) -> dict[str, Any]:
    last = {k: float(v[-1]) for k, v in r.curves.columns.items()} if r.curves is not None else {}

    def num(x: float) -> float | None:
        return x if math.isfinite(x) else None

    return {
        "arm": r.arm,
        "seed": r.seed,
        "path": str(r.path),
        "finished": r.finished,
        "iterations": r.iteration,
        "env_steps": int(last.get("env_steps", 0)),
        "train_wall_s": num(last.get("wall_s", math.nan)),
        "eval_episodes": num(r.final("episodes")),
        "success": num(r.final("success_rate")),
        "return": num(r.final("mean_return")),
        "crash": num(r.final("crash_rate")),
        "obstacle_hit": num(r.final("obstacle_hit_rate")),
        "timeout": num(r.final("timeout_rate")),
    }


def _fmt(x: Any, pct: bool = False) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return f"{100 * x:.1f} %" if pct else f"{x:.4g}"


def _markdown(grid: GridRuns, stats: dict, figures: dict[str, list[Path]], out_dir: Path) -> str:
    lines = [
        f"# Report: grid {grid.name}",
        "",
        f"Grid folder: `{grid.root}`. Written by `curiofly report`.",
        "",
    ]
    lines += ["## Final evaluation: IQM and 95 % stratified-bootstrap CI", ""]
    lines += [f"{stats['method']}, {stats['reps']} bootstrap replications, seed {stats['seed']}.", ""]
    lines += ["| arm | runs | success IQM [95 % CI] | return IQM [95 % CI] |", "|---|---|---|---|"]
    for arm, e in stats["arms"].items():
        cells = []
        for score in SCORES:
            if score in e:
                i = e[score]["iqm"]
                pct = score == "success"
                cells.append(f"{_fmt(i['value'], pct)} [{_fmt(i['ci_low'], pct)}, {_fmt(i['ci_high'], pct)}]")
            else:
                cells.append("–")
        unfinished = f" (+{len(e['unfinished_seeds'])} unfinished)" if e["unfinished_seeds"] else ""
        lines.append(f"| {arm} | {e['runs']}{unfinished} | {cells[0]} | {cells[1]} |")
    poi = stats["probability_of_improvement"]
    lines += ["", f"## Probability of improvement of {poi['target']}", ""]
    if poi["versus"]:
        lines += ["P(X > Y): the chance that a run of X scores above a run of Y (ties count half).", ""]
        lines += ["| X > Y | success [95 % CI] | return [95 % CI] |", "|---|---|---|"]
        for other, v in poi["versus"].items():
            cells = [f"{v[s]['value']:.2f} [{v[s]['ci_low']:.2f}, {v[s]['ci_high']:.2f}]" for s in SCORES]
            lines.append(f"| {poi['target']} > {other} | {cells[0]} | {cells[1]} |")
    else:
        lines.append(f"No finished runs of {poi['target']!r} (or no other arm): nothing to compare.")
    lines += ["", "## Figures", ""]
    for name, paths in figures.items():
        png = next((p for p in paths if p.suffix == ".png"), None)
        if png is not None:
            pdf = png.with_suffix(".pdf").name
            lines += [f"### {name}", "", f"![{name}]({png.relative_to(out_dir)}) ([PDF]({pdf}))", ""]
    lines += ["## Every run", ""]
    head = ("arm", "seed", "finished", "iterations", "env steps", "train time (min)", "eval episodes",
            "success", "return", "crash", "obstacle hit", "timeout")  # fmt: skip
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in stats["runs"]:
        wall = "–" if r["train_wall_s"] is None else f"{r['train_wall_s'] / 60:.1f}"
        eps = "–" if r["eval_episodes"] is None else str(int(r["eval_episodes"]))
        lines.append(
            f"| {r['arm']} | {r['seed']} | {'yes' if r['finished'] else 'no'} | {r['iterations']} | "
            f"{r['env_steps']:,} | {wall} | {eps} | {_fmt(r['success'], True)} | {_fmt(r['return'])} | "
            f"{_fmt(r['crash'], True)} | {_fmt(r['obstacle_hit'], True)} | {_fmt(r['timeout'], True)} |"
        )
    return "\n".join(lines) + "\n"


def default_target(arms: list[str]) -> str:
    """The arm a report compares with the others unless told: 'ppo-hcm' (the paper's method) where the
    grid has it, else the grid's first arm (an ablation's reference)."""
    if not arms:
        raise ValueError("the grid has no arms")
    return "ppo-hcm" if "ppo-hcm" in arms else arms[0]


def write_report(
    grid_dir: str | Path,
    out: str | Path = "",
    target: str = "",
    reps: int = 2000,
    seed: int = 0,
    window: int = 5,
) -> Path:
    """Write the report of ``grid_dir`` to ``out`` (default GRID_DIR/report) and return report.md's path."""
    import matplotlib

    matplotlib.use("Agg")
    grid = load_grid(grid_dir)
    target = target or default_target(list(grid.arms))
    out_dir = Path(out) if out else Path(grid_dir) / "report"
    out_dir.mkdir(parents=True, exist_ok=True)
    colours = arm_colours(list(grid.arms))
    figures: dict[str, list[Path]] = {}
    for stem, (title, _) in CURVE_FIGURES.items():
        figures[title] = draw_curve_figure(grid, stem, out_dir, window)
    heat_arms = [a for a in ("ppo", target) if a in grid.arms] or list(grid.arms)[:2]
    heat = draw_visitation_figure(grid, heat_arms, out_dir)
    if heat:
        figures["Figure 4: visitation heatmaps"] = heat
    flights_arm = target if target in grid.arms else list(grid.arms)[-1]
    flights = draw_flights_figure(grid, flights_arm, out_dir)
    if flights:
        figures[f"Figure 5: flights of {flights_arm}"] = flights
    stats, scores, curves, profiles = compute_stats(grid, target, reps, seed, window)
    for path in _draw_stats(stats, scores, curves, colours, out_dir, profiles):
        name = {"stats_iqm": "IQM of the final scores", "stats_probability_of_improvement":
                "probability of improvement", "stats_performance_profiles": "performance profiles",
                "stats_sample_efficiency": "sample efficiency (IQM curves)"}[path.stem]  # fmt: skip
        figures.setdefault(name, []).append(path)
    stats["figures"] = {name: [str(p.relative_to(out_dir)) for p in paths] for name, paths in figures.items()}
    atomic_write_text(out_dir / "stats.json", json.dumps(stats, indent=1) + "\n")
    report = out_dir / "report.md"
    atomic_write_text(report, _markdown(grid, stats, figures, out_dir))
    return report


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``curiofly report``."""
    parser = OneLineErrorParser(prog="curiofly report", description=__doc__.splitlines()[0])
    parser.add_argument("grid", help="a grid folder written by curiofly grid")
    parser.add_argument("--out", default="", help="report folder (default: GRID/report)")
    parser.add_argument(
        "--target",
        default="",
        help="the arm whose probability of improvement over each other arm is reported, and whose flights "
        "figure 5 shows (default: 'ppo-hcm' where the grid has it, else its first arm)",
    )
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap replications")
    parser.add_argument("--seed", type=int, default=0, help="seed of the bootstraps")
    parser.add_argument(
        "--smooth", type=int, default=5, help="trailing mean over this many iterations (curves)"
    )
    args = parser.parse_or_status(argv)
    if isinstance(args, int):
        return args
    if args.reps < 100 or args.smooth < 1:
        print("curiofly report: error: --reps must be >= 100 and --smooth >= 1", file=sys.stderr)
        return 2
    try:
        import rliable  # noqa: F401
    except ImportError:
        print(
            "curiofly report: error: the statistics need rliable: pip install 'curiofly[grid]'",
            file=sys.stderr,
        )
        return 2
    try:
        report = write_report(args.grid, args.out, args.target, args.reps, args.seed, args.smooth)
    except ValueError as err:
        print(f"curiofly report: error: {err}", file=sys.stderr)
        return 2
    print(f"report: {report}\nstatistics: {report.with_name('stats.json')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
