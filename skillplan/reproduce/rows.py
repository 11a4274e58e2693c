"""Table rows of each ``skillplan reproduce`` experiment, from the runs' reports.

Each builder reads a report (the ``--json`` report of the run's command) and pairs
our figures with what the paper (``planning-to-goal-distributions.tex``) reports.
The paper's numbers come from the task modules where they keep them
(``report["paper_kl_to_goal"]``, ``report["paper"]``); its other results are
stated outcomes, quoted here with their section and figure.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from skillplan.report import ReportKeys
from skillplan.reproduce.table import Row, lookup

__all__ = [
    "arm_rows",
    "ball_rows",
    "ball_summary",
    "dubins_rows",
    "e3_rows",
    "intercept_rows",
    "solve_rows",
]

RowsFn = Callable[[ReportKeys], list[Row]]

_DUBINS = {
    "uniform": ("reaches the goal box, collision-free", "Sec. 8.1, Fig. 2a"),
    "dirac": ("reaches the goal point, collision-free", "Sec. 8.1, Fig. 2b"),
    "gaussian": ("reaches the Gaussian goal, collision-free", "Sec. 8.1, Fig. 2c"),
    "truncated": ("reaches the goal in the box, collision-free", "Sec. 8.1, Fig. 2d"),
    "classifier": ("reaches the learned goal region, collision-free", "Sec. 8.1, Fig. 2e"),
    "gmm-I-mode0": ("ends at one mode (the one its seed heads to)", "Sec. 8.1.3, Fig. 3"),
    "gmm-I-mode1": ("ends at one mode (the one its seed heads to)", "Sec. 8.1.3, Fig. 3"),
    "gmm-M": ("ends between the two modes", "Sec. 8.1.3, Fig. 3"),
    "dirac-beta0.2": ("reaches the goal point, collision-free", "Sec. 8.1, Fig. 2f"),
}
_ROUTES = {
    2.0: "around the obstacles: the only route clear of sigma-point collisions",
    0.2: "nearer the obstacles, through the narrow gap",
}
_ORDERED = ("kl", "ce", "deterministic")
_BALL_FIGURE = {"kl": "4a", "ce": "4b", "logpdf": "4c", "deterministic": "4d"}
_E3 = {
    "low": "all three models: stays upright",
    "middle": "2-comp. MDN: both outcomes (upright, toppled); regressor: half-toppled; "
    "1-comp. MDN: dispersed",
    "high": "all three models: topples",
}
_SOLVE = {
    "cabinet-tall": "1: a low push slides the upright bottle under the shelf",
    "cabinet-dense": "2: a high push topples the bottle, a low push slides it in",
}


def _num(value: Any, digits: int = 3) -> str:
    return "n/a" if value is None else f"{value:.{digits}g}"


def _pct(value: Any) -> str:
    return "n/a" if value is None else f"{100 * value:.0f} %"


def _values(report: ReportKeys, *paths: str) -> dict[str, Any]:
    return {p: lookup(report, p) for p in paths}


def dubins_rows(case: str) -> RowsFn:
    """Rows of one Dubins plan: goal reached and collision-free; the route of Dirac plans."""
    paper, source = _DUBINS[case]

    def rows(r: ReportKeys) -> list[Row]:
        beta = f", beta {r['beta']:g}" if r["beta"] != 2.0 else ""
        if r["goal"] == "gmm" and r["projection"] == "I":
            beta += f", seed to mode {r['config']['init_mode']}"
        prob = r.get("goal_probability")
        detail = f"clearance {r['min_clearance']:.3f} m" + (
            "" if prob is None else f", P(goal) {prob:.2f}"
        )
        if r["goal"] == "gmm":
            x, y = r["terminal_mean"]
            detail += f", ends at ({x:.2f}, {y:.2f})"
        ours = (
            f"{'reached' if r['goal_reached'] else 'NOT reached'}, "
            f"{'collision-free' if r['feasible'] else 'COLLIDES'} ({detail})"
        )
        keys = ["goal_reached", "feasible", "min_clearance", "terminal_mean", "homotopy"]
        out = [
            Row(
                "dubins",
                f"dubins/{case}",
                f"{r['goal']} goal, {r['projection']}-projection{beta}: goal reached",
                paper,
                source,
                ours,
                _values(r, *keys, *(["goal_probability"] if prob is not None else [])),
            )
        ]
        if r["goal"] == "dirac":
            out.append(
                Row(
                    "dubins",
                    f"dubins/{case}",
                    f"dirac goal, beta {r['beta']:g}: route",
                    _ROUTES.get(r["beta"], "-"),
                    "Sec. 8.1, Fig. 2f",
                    str(r["homotopy"]),
                    _values(r, "homotopy", "min_clearance"),
                )
            )
        return out

    return rows


def ball_rows(objective: str) -> RowsFn:
    """``KL(fit || goal)`` of one ball objective against the paper's value."""

    def rows(r: ReportKeys) -> list[Row]:
        return [
            Row(
                "ball",
                f"ball/{objective}",
                f"KL(fit || goal), {objective} objective",
                f"{r['paper_kl_to_goal']:.3f}",
                f"Sec. 8.2, Fig. {_BALL_FIGURE[objective]}",
                f"{r['kl_to_goal']:.3f}",
                _values(r, "kl_to_goal", "paper_kl_to_goal", "rollout_amplifier_distance"),
            )
        ]

    return rows


def ball_summary(reports: dict[str, ReportKeys]) -> list[Row]:
    """The paper's two comparisons across objectives (needs ball/kl, ce, deterministic)."""
    kl, ce, det = (reports[f"ball/{o}"] for o in _ORDERED)

    def order(a: float, b: float) -> str:
        return f"{a:.3f} {'<' if a < b else '>='} {b:.3f}"

    paper = [kl["paper_kl_to_goal"], ce["paper_kl_to_goal"], det["paper_kl_to_goal"]]
    ours = {f"ball/{o}:kl_to_goal": reports[f"ball/{o}"]["kl_to_goal"] for o in _ORDERED}
    dist = {
        f"ball/{o}:rollout_amplifier_distance": reports[f"ball/{o}"]["rollout_amplifier_distance"]
        for o in ("kl", "ce")
    }
    k, c, d = ours.values()
    a, b = dist.values()
    runs = "ball/kl+ball/ce+ball/deterministic"
    return [
        Row(
            "ball",
            runs,
            "KL(fit || goal): kl vs ce, kl vs deterministic",
            f"{order(paper[0], paper[1])}, {order(paper[0], paper[2])}",
            "Sec. 8.2",
            f"{order(k, c)}, {order(k, d)}",
            ours,
        ),
        Row(
            "ball",
            "ball/kl+ball/ce",
            "rollouts' mean closest approach to the amplifier (m): kl vs ce",
            "kl passes close by the amplifier, ce avoids it",
            "Sec. 8.2, Fig. 4a-b",
            order(a, b),
            dist,
        ),
    ]


def intercept_rows(r: ReportKeys) -> list[Row]:
    """Intercept counts, tracking after the intercept and collisions over the seeds."""
    n = len(r["seeds"])
    run, source = "intercept/seeds", "Sec. 8.3, Fig. 5"
    return [
        Row(
            "intercept",
            run,
            f"intercepted (of {n} seeds), step",
            "intercepted (by step 45 in the run shown)",
            source,
            f"{r['intercepted_count']}/{n}, median step {_num(r['intercept_step_median'])}, "
            f"max {r['intercept_step_max']}",
            _values(r, "intercepted_count", "intercept_step_median", "intercept_step_max"),
        ),
        Row(
            "intercept",
            run,
            "after the intercept: steps within the capture radius (mean over seeds)",
            "moves along with the target, deviating slightly",
            source,
            f"{_pct(r['tracking_within_capture_fraction_mean'])}, mean distance "
            f"{_num(r['tracking_mean_distance_mean'])} m",
            _values(r, "tracking_within_capture_fraction_mean", "tracking_mean_distance_mean"),
        ),
        Row(
            "intercept",
            run,
            f"collision-free (of {n} seeds)",
            "avoids the obstacles",
            source,
            f"{r['collision_free_count']}/{n}",
            _values(r, "collision_free_count"),
        ),
    ]


def arm_rows(r: ReportKeys) -> list[Row]:
    """The reachability study and the planner's success against the paper's Sec. 8.4."""
    p, c = r["paper"], r["config"]
    s, poses, trials = c["goal_samples"], c["object_poses"], c["trials"]
    keys = ("unreachable_samples", "unreachable_components", "reached_reachable_component_pct")
    m, sd = ([r[f"{k}_{stat}"] for k in keys] for stat in ("mean", "std"))
    values = [_values(r, f"{k}_mean", f"{k}_std") for k in keys]
    run, source = "arm/study", "Sec. 8.4"
    return [
        Row(
            "arm",
            run,
            "unreachable mixture samples per object pose, % (mean ± std)",
            f"{p['unreachable_samples_mean']:.2f} ± {p['unreachable_samples_std']:.2f} (of 100)",
            source,
            f"{100 * m[0] / s:.1f} ± {100 * sd[0] / s:.1f} (of {s}, {poses} poses)",
            {**values[0], "config.goal_samples": s, "config.object_poses": poses},
        ),
        Row(
            "arm",
            run,
            "unreachable components of 6 per object pose (mean ± std)",
            f"{p['unreachable_components_mean']:.2f} ± {p['unreachable_components_std']:.2f}",
            source,
            f"{m[1]:.2f} ± {sd[1]:.2f}",
            values[1],
        ),
        Row(
            "arm",
            run,
            "plans reaching a reachable component, % (mean ± std over trials)",
            f"{p['reached_reachable_component_pct_mean']:.1f} ± "
            f"{p['reached_reachable_component_pct_std']:.2f}",
            source,
            f"{m[2]:.1f} ± {sd[2]:.2f} ({trials} trials)",
            {**values[2], "config.trials": trials},
        ),
    ]


def e3_rows(card: ReportKeys) -> list[Row]:
    """The App. E.3 comparison per push class, read from a model card (``card["e3"]``)."""
    model = "regressor" if card["model"] == "regressor" else f"{card['components']}-comp. MDN"
    out = []
    for cls, paper in _E3.items():
        e = lookup(card, f"e3.{cls}")
        keys = ["pushes", "sim_topple_freq", "upright_frac", "topple_frac"]
        sim = _pct(e["sim_topple_freq"])
        if "sim_topple_freq_fresh" in e:  # the held-out pushes re-executed
            keys.append("sim_topple_freq_fresh")
            sim += f" (re-run {_pct(e['sim_topple_freq_fresh'])})"
        out.append(
            Row(
                "e3",
                "e3/card",
                f"{cls} pushes (n = {e['pushes']}): sim. topple rate | {model}: "
                "upright / toppled samples",
                paper,
                "App. E.3, Fig. 10",
                f"{sim} | {_pct(e['upright_frac'])} / {_pct(e['topple_frac'])}",
                {f"e3.{cls}.{k}": e[k] for k in keys},
            )
        )
    fresh = card.get("middle_fresh")
    if fresh:
        out.append(
            Row(
                "e3",
                "e3/card",
                f"fresh middle pushes ({fresh['pushes']} x {fresh['sim_repeats']} sims): "
                f"topple frequency, {model} vs simulator",
                "no number given (Fig. 10 is qualitative)",
                "App. E.3",
                f"{_pct(fresh['topple_frac'])} vs {_pct(fresh['sim_topple_freq'])}",
                {f"middle_fresh.{k}": fresh[k] for k in ("pushes", "topple_frac")}
                | {"middle_fresh.sim_topple_freq": fresh["sim_topple_freq"]},
            )
        )
    return out


def solve_rows(scene: str) -> RowsFn:
    """Plan length and executed success of one cabinet scene (Sec. 8.5)."""

    def rows(r: ReportKeys) -> list[Row]:
        run = f"solve/{scene}"
        return [
            Row(
                "solve",
                run,
                f"{scene}: pushes in the plan",
                _SOLVE.get(scene, "-"),
                "Sec. 8.5, Fig. 7b",
                str(r["num_steps"]),
                _values(r, "num_steps"),
            ),
            Row(
                "solve",
                run,
                f"{scene}: success in {r['executions']} PyBullet executions (predicted)",
                "no rate given (the paper shows the plans)",
                "Sec. 8.5",
                f"{_pct(r['executed_success_rate'])} (predicted {_pct(r['predicted_success'])})",
                _values(r, "executed_success_rate", "predicted_success", "executions"),
            ),
        ]

    return rows
