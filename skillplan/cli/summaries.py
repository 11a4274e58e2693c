"""Short human summaries of the commands' reports: the headline numbers in a few lines.

The full report goes to ``--json PATH`` (``--json -``: stdout, instead of the
summary). Each function takes the report a command emits and returns its lines.
"""

from __future__ import annotations

from typing import Any

from skillplan.report import ReportKeys


def _g(value: Any, digits: int = 3) -> str:
    """A number to ``digits`` significant digits; ``None`` as ``n/a``."""
    return "n/a" if value is None else f"{value:.{digits}g}"


def _pct(fraction: float | None) -> str:
    return "n/a" if fraction is None else f"{100 * fraction:.0f} %"


def _point(xy: Any) -> str:
    return "(" + ", ".join(f"{v:.2f}" for v in xy) + ")"


def solve(report: ReportKeys) -> list[str]:
    """Scene, plan (one line per push), predicted and executed success, acceptance, times."""
    steps = report["steps"]
    verdict = "accepted" if report["accepted"] else "NOT accepted"
    lines = [
        f"solve {report['scene']}: {len(steps)}-push plan, predicted success "
        f"{_pct(report['predicted_success'])}, {verdict} "
        f"(goal loss {report['goal_loss']['loss']} {_g(report['goal_loss']['value'])})"
    ]
    for i, step in enumerate(steps, 1):
        p = step["params"]
        lines.append(
            f"  push {i}: yaw {p['yaw_deg']:.1f} deg, height {100 * p['height']:.0f} % "
            f"of its range, offset {100 * p['offset']:+.0f} % of the half-width, "
            f"travel {100 * p['travel']:.1f} cm"
        )
    if report.get("executions"):
        replanned = " (re-planning after each push)" if report["replan"] else ""
        lines.append(
            f"executed {report['executions']} times in PyBullet{replanned}: success "
            f"{_pct(report['executed_success_rate'])}, settled "
            f"{_pct(report['executed_settled_rate'])}"
        )
    lines.append(
        f"plan {report['plan_time_s']:.2f} s, total {report['wall_time_s']:.2f} s, "
        f"seed {report['seed']}"
    )
    return lines


def ball(report: ReportKeys) -> list[str]:
    """KL of the rollouts' fit to the goal against the paper's, terminal mean, times."""
    return [
        f"ball, objective {report['objective']}: KL(fit || goal) = {_g(report['kl_to_goal'])} "
        f"(paper {_g(report['paper_kl_to_goal'])}) over {report['rollouts']} rollouts "
        f"of {report['plans']} plan(s)",
        f"terminal mean {_point(report['terminal_mean'])} m, goal mean "
        f"{_point(report['goal_mean'])} m; closest approach to the amplifier "
        f"{report['rollout_amplifier_distance_min']:.2f} m",
        f"plan {report['plan_time_s']:.2f} s, total {report['wall_time_s']:.2f} s, "
        f"seed {report['seed']}",
    ]


def dubins(report: ReportKeys) -> list[str]:
    """Goal, projection, feasibility, goal probability, route, times."""
    feasible = "feasible" if report["feasible"] else "NOT feasible"
    reached = "goal reached" if report["goal_reached"] else "goal NOT reached"
    return [
        f"dubins, goal {report['goal']}, {report['projection']}-projection, beta "
        f"{_g(report['beta'])}: {feasible}, {reached} "
        f"(goal probability {_g(report['goal_probability'])})",
        f"route {report['homotopy']}, min clearance {_g(report['min_clearance'])} m, "
        f"terminal mean {_point(report['terminal_mean'])} m",
        f"total {report['wall_time_s']:.2f} s, seed {report['seed']}",
    ]


def intercept(report: ReportKeys) -> list[str]:
    """One run: intercept step and distances; a study over seeds: the counts."""
    if "seeds" in report:
        n = len(report["seeds"])
        return [
            f"intercept over {n} seeds: intercepted {report['intercepted_count']}/{n} "
            f"(median step {_g(report['intercept_step_median'])}), collision free "
            f"{report['collision_free_count']}/{n}",
            f"total {report['wall_time_s']:.1f} s, seeds {report['seed']}.."
            f"{report['seed'] + n - 1}",
        ]
    hit = (
        f"intercepted at step {report['intercept_step']}"
        if report["intercepted"]
        else "NOT intercepted"
    )
    safe = "collision free" if report["collision_free"] else "COLLIDED"
    return [
        f"intercept: {hit} of {report['mpc_steps']}, final distance "
        f"{_g(report['final_distance'])} m (capture radius {_g(report['capture_radius'])} m), "
        f"{safe}",
        f"{report['mpc_steps_per_s']:.1f} MPC steps/s, total {report['wall_time_s']:.2f} s, "
        f"seed {report['seed']}",
    ]


def arm(report: ReportKeys) -> list[str]:
    """The reachability study's means against the paper's, the planner's median time."""
    paper, config = report["paper"], report["config"]

    def stat(key: str) -> str:
        ours = f"{report[key + '_mean']:.3g} +- {report[key + '_std']:.3g}"
        theirs = (key + "_mean") in paper and key + "_std" in paper
        return ours + (
            f" (paper {_g(paper[key + '_mean'])} +- {_g(paper[key + '_std'])})" if theirs else ""
        )

    return [
        f"arm, {config['object_poses']} object pose(s) x {config['trials']} trial(s):",
        f"  unreachable goal samples {stat('unreachable_samples')}",
        f"  unreachable components {stat('unreachable_components')}",
        f"  reachable components reached (%) {stat('reached_reachable_component_pct')}",
        f"plan time median {report['plan_time_s_median']:.3f} s, total "
        f"{report['wall_time_s']:.1f} s, seed {report['seed']}",
    ]


def collect(report: ReportKeys) -> list[str]:
    """Pushes, rows, shards, rate, where."""
    resumed = f", {report['resumed_shards']} shard(s) resumed" if report["resumed_shards"] else ""
    return [
        f"collect: {report['pushes']} pushes ({report['rows']} rows, {report['shards']} "
        f"shard(s){resumed}) in {report['out']}",
        f"{report['computed_pushes']} simulated at {report['pushes_per_s']:.1f} pushes/s on "
        f"{report['workers']} worker(s) ({report['backend']}), pusher {report['pusher']}, "
        f"seed {report['seed']}",
    ]


def train(report: ReportKeys) -> list[str]:
    """Model, validation NLL (or loss), epochs, time, where the checkpoint went."""
    metrics = report["metrics"]
    score = (
        f"val NLL {_g(report['val_nll'])}"
        if report["val_nll"] is not None
        else f"val loss {_g(metrics['val_loss'])}"
    )
    return [
        f"train {report['model']} ({report['components']} component(s)): {score} "
        f"after {report['epochs_run']} epochs (best {report['best_epoch']}), "
        f"{report['train_time_s']:.1f} s training, seed {report['seed']}",
        f"checkpoint {report['checkpoint']}, card {report['card']}",
    ]


def timings(report: ReportKeys, name: str = "") -> list[str]:
    """A benchmark: one line per measured part (nested parts dotted) with its numbers and
    labels; lists are left to the report."""
    here = [
        f"{k} {v if isinstance(v, str) else _g(v)}"
        for k, v in report.items()
        if isinstance(v, (int, float, str)) and not isinstance(v, bool)
    ]
    lines = [(f"{name}: " if name else "") + ", ".join(here)] if here else []
    for k, v in report.items():
        if isinstance(v, dict):
            lines += timings(v, f"{name}.{k}" if name else k)
    return lines


def startup(report: ReportKeys) -> list[str]:
    """``bench cli``: a table of the cases' median times (and ``--before``'s), the maxima."""
    before = report["before"] is not None
    columns = ["command", "exit", *(["before (s)", "now (s)", "ratio"] if before else ["s"])]
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for label, case in report["cases"].items():
        cells = [f"`{label}`", str(case["exit_code"])]
        if before:
            cells += [f"{case['before_median_s']:.2f}", f"{case['median_s']:.2f}"]
            cells.append(f"{case['ratio']:.1f}x")
        else:
            cells.append(f"{case['median_s']:.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    load = report["load_average"]
    lines.append(
        f"--help at most {report['help_max_s']:.2f} s, argument errors at most "
        f"{report['error_max_s']:.2f} s; medians of {report['repeats']} turn(s), load "
        f"{load['before'][0]} before, {load['after'][0]} after"
    )
    return lines
