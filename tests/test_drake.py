"""Multiple shooting through Drake (SNOPT, IPOPT): derivatives and plans on the Dubins task."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
import torch

from skillplan.tasks import dubins

pytest.importorskip("pydrake")

from skillplan.solvers.drake import MultipleShooting

D = torch.float64


def exact_values(nlp: MultipleShooting, z: torch.Tensor) -> torch.Tensor:
    """``[cost, defects, inequalities]`` of ``z`` through the autograd-safe pieces."""
    U, X = nlp.split(z)
    before = torch.cat([nlp.x0[None], X[:-1]])
    f = nlp.step(torch.cat([before, U], -1)[None])[0]
    g = nlp.state_values(X[None])[0]
    cost = nlp.goal_loss(X[-1:][None])[0, 0]
    return torch.cat([cost, (X - f).flatten(), g.flatten()])


@pytest.mark.parametrize(("goal", "beta"), [("uniform", 2.0), ("dirac", 0.2)])
def test_multiple_shooting_derivatives_match_autograd(goal: str, beta: float) -> None:
    """Blockwise central differences against autograd to 1e-8 (relative to the largest
    entry), at the rolled-out seed (zero defects) and off it; the declared sparsity
    pattern covers every nonzero."""
    config = dubins.Config(goal=goal, beta=beta)
    setup = dubins.build(config)
    nlp = MultipleShooting(setup.problem)
    seed = dubins.route_seeds(config, setup)[0].actions
    guess = torch.as_tensor(nlp.initial_guess(seed))
    gen = torch.Generator().manual_seed(0)
    for z in (guess, guess + 1e-3 * torch.randn(guess.shape, generator=gen, dtype=D)):
        cost, grad, values, jac, r = nlp.evaluate(z)
        exact = torch.autograd.functional.jacobian(lambda v: exact_values(nlp, v), z)
        expected = exact_values(nlp, z).detach()
        assert cost == pytest.approx(float(expected[0]), abs=1e-12)
        assert torch.allclose(values, expected[1:], atol=1e-12, rtol=0)
        fast = torch.cat([grad[None], jac])
        assert (fast - exact).abs().max() <= 1e-8 * exact.abs().max()
        pattern = np.zeros(jac.shape, dtype=bool)
        rows, cols = zip(*nlp.sparsity(int(r)), strict=True)
        pattern[list(rows), list(cols)] = True
        assert not exact[1:].numpy()[~pattern].any()
    assert float(exact_values(nlp, guess)[1 : 1 + nlp.T * nlp.d].abs().max()) < 1e-12


@pytest.mark.parametrize("backend", ["snopt", "ipopt"])
def test_drake_backends_plan_feasibly(backend: str) -> None:
    report = dubins.run(dubins.Config.reduced(goal="dirac", backend=backend))
    assert report["feasible"] and report["goal_reached"] and report["homotopy"] == "above"
    assert report["solver"]["backend"] == backend and report["attempts"][0]["iterations"] > 0


def test_cli_backend_snopt(tmp_path, monkeypatch, capsys) -> None:
    import skillplan.cli as cli
    import skillplan.cli.plan_dubins  # noqa: F401  (registers ``plan dubins``)

    if not any(g.typer_instance is cli.plan_app for g in cli.app.registered_groups):
        cli.app.add_typer(cli.plan_app, name="plan")
    out = tmp_path / "report.json"
    args = ["plan", "dubins", "--reduced", "--backend", "snopt", "--json", str(out)]
    monkeypatch.setattr(sys, "argv", ["skillplan", *args])
    with pytest.raises(SystemExit) as exit_info:
        cli.main()
    assert int(exit_info.value.code or 0) == 0
    report = json.loads(out.read_text())
    assert report["feasible"] and report["goal_reached"] and report["solver"]["backend"] == "snopt"


@pytest.mark.slow
def test_snopt_at_paper_settings_keeps_the_dubins_results() -> None:
    """SNOPT (the paper's solver) on the multiple-shooting NLP: the same routes as SLSQP."""
    uniform = dubins.run(dubins.Config(goal="uniform", backend="snopt"))
    assert uniform["feasible"] and uniform["goal_reached"] and uniform["goal_probability"] >= 0.9
    narrow = dubins.run(dubins.Config(goal="dirac", beta=0.2, backend="snopt"))
    wide = dubins.run(dubins.Config(goal="dirac", beta=2.0, backend="snopt"))
    assert narrow["feasible"] and narrow["goal_reached"] and narrow["homotopy"] == "gap"
    assert wide["feasible"] and wide["goal_reached"] and wide["homotopy"] == "above"
