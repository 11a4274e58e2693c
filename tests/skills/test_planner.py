"""Skill planner: push Problems on the core stack, chaining, costs, solvers on known answers."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial import Delaunay

from skillplan.skills.model.checkpoint import load_model
from skillplan.skills.objects.geometry import ObjectGeometry
from skillplan.skills.plan.planner import (
    PlannerConfig,
    SkillPlan,
    SkillPlanner,
    shortest_good_enough,
)
from skillplan.skills.plan.pushes import PushGeometry
from skillplan.skills.plan.solve import DEFAULT_MODEL
from skillplan.skills.sim.sampling import PushSampling, place_object
from skillplan.solvers import CoordinateSearch

NO_BOXES = (torch.zeros(0, 3, dtype=torch.float64), torch.zeros(0, 3, dtype=torch.float64))


@pytest.fixture(scope="module")
def geometry() -> ObjectGeometry:
    return ObjectGeometry.load()


@pytest.fixture(scope="module")
def pushes(geometry) -> PushGeometry:
    return PushGeometry(geometry, PushSampling(), 0.01)


def mean_pose(geometry: ObjectGeometry) -> torch.Tensor:
    return torch.from_numpy(place_object(geometry, 0, np.array([0.66, 0.0]), np.pi / 2))


class Slide:
    """Stub model: the object slides ``gain * travel`` along the push with Gaussian noise.

    Its two-step outcome is known in closed form: for pushes along world +x the
    x displacement is ``gain * (travel_1 + travel_2)`` with variance ``2 noise^2``.
    """

    def __init__(self, gain: float, noise: float) -> None:
        self.gain, self.noise = gain, noise

    def sample(self, initial, push, generator):
        d = push[..., 7:10] - push[..., 0:3]  # object-frame push vector
        from roma import unitquat_to_rotmat

        world = (unitquat_to_rotmat(initial[..., 3:]) @ d.unsqueeze(-1)).squeeze(-1)
        world[..., 2] = 0
        eps = torch.randn(initial.shape[:-1], generator=generator, dtype=initial.dtype)
        step = world / world.norm(dim=-1, keepdim=True)
        length = self.gain * world.norm(dim=-1) + self.noise * eps
        out = initial.clone()
        out[..., :3] += step * length.unsqueeze(-1)
        return out


class PlanarGoal(torch.distributions.Distribution):
    """A goal over poses ``[..., 7]``: an isotropic 2 cm Gaussian on the x-y position."""

    arg_constraints: dict = {}

    def __init__(self, target: torch.Tensor) -> None:
        self.target = target
        super().__init__(torch.Size(), torch.Size([7]), validate_args=False)

    def log_prob(self, p):
        return -0.5 * ((p[..., :2] - self.target) ** 2).sum(-1) / 0.02**2


def evaluate(plan: SkillPlanner, theta, particles, seed):
    """Evaluate ``theta [B, S, 5]`` on ``particles [P, 14]`` with the draws of ``seed``."""
    problem = plan.problem(theta.shape[1], particles)
    return problem.evaluate(theta, torch.Generator().manual_seed(seed))


def planner(model, pushes, geometry, position_std=0.005, goal_x=0.9, **config) -> SkillPlanner:
    target = torch.tensor([goal_x, 0.0], dtype=torch.float64)

    def contains(p):
        return (p[..., :2] - target).norm(dim=-1) < 0.03

    return SkillPlanner(
        model,
        pushes,
        PlanarGoal(target),
        contains,
        NO_BOXES,
        mean_pose(geometry),
        position_std,
        0.02,
        PlannerConfig(**config),
    )


def test_chain_matches_direct_two_step_sampling(geometry, pushes):
    """The push Problem's rollout == sampling the shipped model by hand, step by step."""
    model = load_model(DEFAULT_MODEL)
    plan = planner(model, pushes, geometry)
    theta = torch.tensor(
        [[[0.1, 0.9, 0.0, 0.02, 0.1], [-0.2, 0.05, 0.3, 0.02, 0.2]]], dtype=torch.float64
    )
    particles = plan.particles(32, torch.Generator().manual_seed(1))
    got = evaluate(plan, theta, particles, 7).trajectory.particles[0, ..., :7]  # [3, 32, 7]
    gen = torch.Generator().manual_seed(7)
    x = particles[:, :7]
    for s in range(2):
        anchor = mean_pose(geometry) if s == 0 else x
        start, end, quat = pushes.segment(anchor, theta[0, s])
        start, end = start.expand(32, 3), end.expand(32, 3)
        push = PushGeometry.object_frame(x, start, end, quat.expand(32, 4))
        x = model.sample(x.float(), push.float(), gen).double()
        x = torch.cat([x[:, :3], x[:, 3:] / x[:, 3:].norm(dim=-1, keepdim=True)], -1)
        torch.testing.assert_close(got[s + 1], x, rtol=0, atol=1e-12)


def test_chain_two_steps_against_closed_form(geometry, pushes):
    """Through a stub with a known outcome: mean and variance of the two-step displacement."""
    gain, noise, n = 0.5, 0.01, 20000
    plan = planner(Slide(gain, noise), pushes, geometry, position_std=1e-9)
    theta = torch.tensor(
        [[[0.0, 0.1, 0.0, 0.02, 0.1], [0.0, 0.1, 0.0, 0.02, 0.2]]], dtype=torch.float64
    )
    particles = plan.particles(n, torch.Generator().manual_seed(0))
    final = evaluate(plan, theta, particles, 1).trajectory.particles[0, -1]
    dx = (final[:, 0] - particles[:, 0]).numpy()
    # each push's length (start to end) is clearance + travel
    want_mean = gain * ((0.02 + 0.1) + (0.02 + 0.2))
    want_var = 2 * noise**2
    se = np.sqrt(want_var / n)
    assert abs(dx.mean() - want_mean) < 5 * se
    assert abs(dx.var() - want_var) < 5 * want_var * np.sqrt(2 / n)


def test_prepush_cost_rejects_penetrating_starts(geometry, pushes):
    """Under a wide belief a small clearance puts the pre-push pose inside some particles."""

    class Still:
        def sample(self, initial, push, generator):
            return initial.clone()

    plan = planner(
        Still(),
        pushes,
        geometry,
        position_std=0.02,
        prepush_weight=1000.0,
        offset_weight=0.0,
        height_weight=0.0,
        face_weight=0.0,
    )
    particles = plan.particles(256, torch.Generator().manual_seed(0))
    theta = torch.tensor(
        [[[0.0, 0.1, 0.0, 0.01, 0.1]], [[0.0, 0.1, 0.0, 0.03, 0.1]]], dtype=torch.float64
    )
    ev = evaluate(plan, theta, particles, 0)
    _, _, push = plan.dynamics.layout(particles, theta[:, :1])  # [2, 256, 14]
    prepush = pushes.prepush_penetration(push).mean(-1)  # [2]
    assert float(prepush[0]) > 0.0 and float(prepush[0]) > float(prepush[1])
    torch.testing.assert_close(ev.goal_loss[0], ev.goal_loss[1])  # nothing moves
    torch.testing.assert_close(ev.running_cost, 1000.0 * prepush)  # the only cost here
    # the penetration is real: the common start point lies inside some particles' hulls
    start = plan.dynamics.layout(particles, theta[0])[0][0].numpy()
    hulls = pushes.world_hull(particles[:, :7]).numpy()  # [P, V, 3]
    inside = [Delaunay(h).find_simplex(start) >= 0 for h in hulls]
    assert any(inside) and not all(inside)


@pytest.mark.parametrize("solver", ["cem", "mppi"])
def test_solvers_find_the_push_length_of_a_known_goal(geometry, pushes, solver):
    """With the stub, a goal ``d`` ahead needs a push of length ``d / gain`` along +x;
    the core CEM and MPPI both find it on the same push Problem."""
    high = pushes.bounds()[1]
    d = 0.6 * 0.5 * float(high[3] + high[4])  # 60 % of the stub's longest slide
    plan = planner(
        Slide(0.5, 0.002),
        pushes,
        geometry,
        position_std=1e-9,
        goal_x=0.66 + d,
        max_steps=1,
        num_samples=128,
        num_elites=12,
        iterations=12,
        particles=16,
        eval_particles=64,
        solver=solver,
    )
    result = plan.solve(seed=0)
    yaw, _, _, clearance, travel = result.theta[0].tolist()
    assert abs(yaw) < 0.15
    assert 0.5 * (clearance + travel) * np.cos(yaw) == pytest.approx(d, abs=0.015)
    assert result.predicted_success > 0.9 and result.num_steps == 1


def test_refine_moves_a_plan_to_the_bound_its_goal_needs(geometry, pushes):
    """A goal beyond the stub's longest slide: the best plan pushes as far as the data
    allows; the coordinate search gets there from a plan 10 cm short, never raising cost."""
    high = pushes.bounds()[1]
    plan = planner(Slide(0.5, 0.002), pushes, geometry, position_std=1e-9, goal_x=1.2)
    problem = plan.problem(1, plan.particles(64, torch.Generator().manual_seed(0)))
    start = torch.tensor([[0.0, 0.1, 0.0, 0.02, float(high[4]) - 0.1]], dtype=torch.float64)
    before = CoordinateSearch(0).solve(problem, init=start, seed=1)
    after = CoordinateSearch(4).solve(problem, init=start, seed=1)
    assert after.cost < before.cost
    assert float(after.actions[0, 4]) == pytest.approx(float(high[4]))
    assert float(after.actions[0, 3]) > 0.02  # a longer clearance lengthens the push too
    again = CoordinateSearch(0).solve(problem, init=after.actions, seed=1)
    assert again.cost == after.cost  # common random numbers: the same draws, the same cost


def test_closed_loop_replans_what_open_loop_cannot_correct(geometry, pushes):
    """After a push the object is seen 6 cm off to the side. Open loop, the rest of the
    plan keeps its world direction and misses the goal; re-planned from a belief
    centred at the observation (warm started from that rest) it turns and reaches it.
    (The stub slides whichever face is pushed, so turning costs nothing: no face cost.)"""
    high = pushes.bounds()[1]
    d = 0.6 * 0.5 * float(high[3] + high[4])
    settings = dict(
        max_steps=1, num_samples=128, num_elites=12, iterations=8, particles=16, face_weight=0.0
    )
    plan = planner(Slide(0.5, 0.002), pushes, geometry, 1e-9, 0.66 + d, **settings)
    rest = plan.solve(seed=0).theta  # the remaining push, planned from the mean pose
    seen = mean_pose(geometry)
    seen[1] += 0.06  # where the robot observes the object before that push
    replanner = SkillPlanner(
        plan.dynamics.model,
        pushes,
        plan.goal,
        plan.contains,
        NO_BOXES,
        seen,
        1e-9,
        0.02,
        plan.config,
    )
    check = replanner.problem(1, replanner.particles(256, torch.Generator().manual_seed(3)))
    open_loop = replanner.assess(rest, check, seed=4)
    closed_loop = replanner.solve(seed=1, warm=rest)
    assert open_loop.predicted_success < 0.1
    assert closed_loop.predicted_success > 0.9
    assert float(closed_loop.theta[0, 0]) < float(rest[0, 0]) - 0.05  # turned back to y = 0


def test_shortest_good_enough_plan():
    def plan(steps, success, cost):
        return SkillPlan(torch.zeros(steps, 5), 0.0, 0.0, success, cost, None, None)  # type: ignore[arg-type]

    one, two, three = plan(1, 0.95, 3.0), plan(2, 0.97, -1.0), plan(3, 0.99, -2.0)
    assert shortest_good_enough([one, two, three], accept=0.9, tolerance=0.02) is one
    # none reaches accept: the shortest within tolerance of the best success, whatever the cost
    one, two, three = plan(1, 0.54, -6.6), plan(2, 0.88, -4.7), plan(3, 0.89, -4.0)
    assert shortest_good_enough([one, two, three], accept=0.9, tolerance=0.02) is two
    assert shortest_good_enough([one, two, three], accept=0.9, tolerance=0.0) is three


def test_one_planning_stack():
    """The skills build Problems and call the core solvers: no CEM update, chaining loop
    or particle cross-entropy of their own."""
    from pathlib import Path

    import skillplan.skills

    package = Path(skillplan.skills.__file__).parent
    sources = {str(p.relative_to(package)): p.read_text() for p in package.rglob("*.py")}
    sources["bench/solve.py"] = (package.parent / "bench" / "solve.py").read_text()
    for name, text in sources.items():
        for core in ("cem_refit", "cem_sample", "chain_samples", "log_prob(final"):
            assert core not in text, f"skills/{name} uses {core!r}: that is the core's job"
    # the Problem's dynamics, the one-push predictions of the E.3 comparison and the
    # benchmark of the model's throughput
    samplers = sorted(n for n, t in sources.items() if "model.sample(" in t)
    assert samplers == ["bench/solve.py", "model/e3.py", "plan/problem.py"], samplers
