"""``--device``: CUDA where it is present (tests skipped without a GPU), a clear refusal
where it is not; the CPU path's numbers do not change with the device plumbing."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from skillplan._paths import DATA_DIR
from skillplan.backend import check_backend
from skillplan.devices import check_recording, on_device, seeded_generator
from skillplan.skills.model.checkpoint import load_model
from skillplan.skills.plan.problem import PushDynamics, initial_particles, perturb_poses
from skillplan.skills.plan.solve import DEFAULT_MODEL, prepare

ROOT = DATA_DIR.parent
needs_cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
TRAIN = ["train", "--data", str(DATA_DIR / "push-sample"), "--no-progress"]
TRAIN += ["--config", str(ROOT / "training" / "tiny.toml"), "--force"]


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "skillplan.cli", *args], capture_output=True, text=True, timeout=600
    )


@pytest.mark.skipif(torch.cuda.is_available(), reason="a CUDA device is present")
def test_cuda_without_a_gpu_is_one_line_and_exit_2(tmp_path: Path):
    for args in (
        [*TRAIN, "--out", str(tmp_path / "m.safetensors"), "--device", "cuda"],
        ["solve", "--reduced", "--no-progress", "--device", "cuda"],
        ["plan", "ball", "--reduced", "--no-progress", "--device", "cuda"],
    ):
        done = cli(*args)
        assert done.returncode == 2, done.stderr
        assert done.stderr.strip().splitlines() == [
            "skillplan: error: --device cuda requested but no CUDA device is available"
        ]
    assert not (tmp_path / "m.safetensors").exists()


def test_recordings_and_ray_tasks_stay_on_the_cpu():
    """Refused by name before anything runs (no GPU needed to check the rule)."""
    check_recording("cpu", "fig.png")
    check_recording("cuda", None, None)
    with pytest.raises(ValueError, match="--rerun and --figure record a CPU run"):
        check_recording("cuda", None, "fig.png")
    with pytest.raises(ValueError, match="Ray tasks run on the CPU"):
        check_backend("ray", device="cuda")
    with on_device("cpu") as dev:
        assert dev.type == "cpu" and seeded_generator(0).device.type == "cpu"
    assert torch.get_default_device().type == "cpu"


def particles_and_push(setup, n: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``n`` particles of the scene's initial belief and one central push ``[n, 5]``."""
    generator = torch.Generator().manual_seed(0)
    mean = setup.initial_mean.to(setup.pushes.dtype)
    poses = perturb_poses(mean, setup.pushes.com, n, 0.01, 0.05, generator)
    low, high = setup.pushes.bounds()
    return initial_particles(poses, mean), ((low + high) / 2).expand(n, -1)


def push_draws(device: str, n: int = 4000) -> torch.Tensor:
    """Final positions ``[n, 3]`` of ``n`` particles after one push, drawn on ``device``."""
    setup = prepare("cabinet-tall", DEFAULT_MODEL, device)
    x, push = particles_and_push(setup, n)
    with torch.inference_mode():
        return PushDynamics(setup.model, setup.pushes).sample_step(
            x, push, torch.Generator().manual_seed(1)
        )[:, :3]


def test_cpu_draws_come_from_the_planners_generator():
    """On the CPU the model draws with the planner's own generator (the plans of a seed
    are those of before --device existed): the same numbers as calling the model."""
    setup = prepare("cabinet-tall", DEFAULT_MODEL)
    assert next(setup.model.parameters()).device.type == "cpu"
    dynamics = PushDynamics(setup.model, setup.pushes)
    x, push = particles_and_push(setup, 300)
    with torch.inference_mode():
        got = dynamics.sample_step(x, push, torch.Generator().manual_seed(2))
        _, _, object_push = dynamics.layout(x, push)
        want = setup.model.sample(
            x[..., :7].float(), object_push.float(), torch.Generator().manual_seed(2)
        )
    assert torch.equal(got[:, :3], want[:, :3].to(got.dtype))


@needs_cuda
def test_push_model_on_cuda_draws_the_cpu_distribution():
    """4000 draws per device: the means agree within 5 standard errors, spreads within 10 %."""
    cpu, cuda = push_draws("cpu"), push_draws("cuda")
    assert cuda.device.type == "cpu" and cuda.dtype == cpu.dtype  # particles stay put
    se = (cpu.var(0) / len(cpu) + cuda.var(0) / len(cuda)).sqrt()
    assert ((cpu.mean(0) - cuda.mean(0)).abs() <= 5 * se + 1e-9).all()
    assert ((cpu.std(0) / cuda.std(0).clamp_min(1e-12) - 1).abs() < 0.1).all()


@needs_cuda
def test_train_and_solve_on_cuda(tmp_path: Path):
    cpu_model, cuda_model = tmp_path / "cpu.safetensors", tmp_path / "cuda.safetensors"
    for path, device in ((cpu_model, "cpu"), (cuda_model, "cuda")):
        done = cli(*TRAIN, "--out", str(path), "--device", device, "--json", str(path) + ".json")
        assert done.returncode == 0, done.stderr
    cards = [json.loads(Path(str(p) + ".json").read_text()) for p in (cpu_model, cuda_model)]
    assert cards[1]["device"] == "cuda"
    # the same recipe on both devices: held-out NLPs within 0.5 nats
    assert abs(cards[0]["val_nll"] - cards[1]["val_nll"]) < 0.5
    load_model(cuda_model, kind="mdn")  # the saved weights load on the CPU
    out = tmp_path / "solve.json"
    args = ["solve", "--reduced", "--max-steps", "1", "--execute", "4", "--no-progress"]
    done = cli(*args, "--device", "cuda", "--json", str(out))
    assert done.returncode == 0, done.stderr
    report = json.loads(out.read_text())
    assert report["device"] == "cuda" and report["num_steps"] == 1
    assert 0.0 <= report["executed_success_rate"] <= 1.0


@needs_cuda
def test_plan_tasks_on_cuda_match_the_cpu_outcomes():
    """Another random stream on the GPU, the same outcomes: the ball's KL to the goal within
    a factor 3 (plus 0.05) of the CPU's, the intercept made, the arm study's sizes."""
    from skillplan.tasks import arm, ball, intercept

    cpu, cuda = (ball.run(ball.Config.reduced(), seed=0, device=d) for d in ("cpu", "cuda"))
    assert cuda["device"] == "cuda" and cpu["device"] == "cpu"
    assert cuda["kl_to_goal"] < 3 * cpu["kl_to_goal"] + 0.05
    config = intercept.Config.reduced()
    cpu, cuda = (intercept.run(config, seed=0, device=d) for d in ("cpu", "cuda"))
    assert cuda["intercepted"] == cpu["intercepted"]
    cpu, cuda = (arm.run(arm.Config.reduced(), seed=0, device=d) for d in ("cpu", "cuda"))
    assert len(cuda["poses"]) == len(cpu["poses"]) == 2
    assert 0 <= cuda["unreachable_components_mean"] <= 6
