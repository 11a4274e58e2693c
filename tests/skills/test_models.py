"""Skill-effect models: 6D rotations, the SE(3) tangent density, the MDN, checkpoints."""

from __future__ import annotations

import hashlib
import json
import math
import pickle
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import roma
import torch
from safetensors.torch import save_file
from scipy.spatial.transform import Rotation
from scipy.special import logsumexp
from scipy.stats import multivariate_normal

from skillplan.propagation import Dynamics, chain_samples
from skillplan.skills.model import se3
from skillplan.skills.model.checkpoint import (
    CHECKPOINT_FORMAT,
    canonical_header,
    load_model,
    save_model,
)
from skillplan.skills.model.networks import (
    MixtureDensityNetwork,
    ModelSpec,
    PointRegressor,
    build_model,
)

DATA = Path(__file__).resolve().parents[2] / "data"
SMALL = ModelSpec(kind="mdn", components=2, hidden=(16,))


def random_poses(n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    quat = roma.random_unitquat(n, dtype=torch.float64)
    return torch.cat([0.1 * torch.randn(n, 3, generator=g, dtype=torch.float64), quat], -1)


def small_model(seed: int = 0, spec: ModelSpec = SMALL) -> MixtureDensityNetwork | PointRegressor:
    torch.manual_seed(seed)
    model = build_model(spec).double()
    with torch.no_grad():  # scramble the output layer so the components differ clearly
        last = model.net[-1]
        for p in last.parameters():
            p.normal_(0.0, 0.5)
        if spec.kind == "mdn":  # scales ~0.2 (rad): no wrap-around beyond |w| = pi
            per = last.out_features // spec.components
            cov = torch.cat([torch.arange(10, per) + k * per for k in range(spec.components)])
            last.weight[cov] *= 0.1
            last.bias[cov] = torch.where(
                torch.arange(len(cov)) % (per - 10) < 6, -1.5, 0.0
            ).double()
    return model.eval()


def test_6d_round_trip():
    rot = roma.random_rotmat(500, dtype=torch.float64)
    torch.testing.assert_close(se3.from_6d(se3.to_6d(rot)), rot, atol=1e-12, rtol=0)
    x = torch.randn(500, 6, dtype=torch.float64)
    r = se3.from_6d(x)
    torch.testing.assert_close(r.mT @ r, torch.eye(3, dtype=torch.float64).expand(500, 3, 3))
    torch.testing.assert_close(torch.linalg.det(r), torch.ones(500, dtype=torch.float64))
    # Gram-Schmidt keeps the first column's direction and the plane of the first two
    a, b = x.reshape(500, 3, 2).unbind(-1)
    torch.testing.assert_close(r[..., 0], a / a.norm(dim=-1, keepdim=True))
    assert torch.allclose(torch.linalg.det(torch.stack([r[..., 0], r[..., 1], b], -1)), 0 * a[:, 0])
    # against SciPy's quaternion convention (xyzw) for the pose helper
    q = roma.random_unitquat(50, dtype=torch.float64)
    _, m = se3.pose_to_matrix(torch.cat([torch.zeros(50, 3, dtype=torch.float64), q], -1))
    np.testing.assert_allclose(m.numpy(), Rotation.from_quat(q.numpy()).as_matrix(), atol=1e-12)


def test_pose_delta_round_trip_in_object_frame():
    a, b = random_poses(100, 1), random_poses(100, 2)
    dp, dr = se3.pose_delta(a, b)
    back = se3.apply_delta(a, dp, dr)
    torch.testing.assert_close(back[:, :3], b[:, :3])
    # same rotation (quaternions up to sign)
    assert torch.allclose((back[:, 3:] * b[:, 3:]).sum(-1).abs(), torch.ones(100, dtype=b.dtype))
    # the delta is in the initial object frame: R^T (p' - p)
    ra = Rotation.from_quat(a[:, 3:].numpy())
    np.testing.assert_allclose(dp.numpy(), ra.inv().apply((b[:, :3] - a[:, :3]).numpy()))


def test_exp_jacobian_closed_form():
    w = torch.randn(200, 3, dtype=torch.float64)
    w = w / w.norm(dim=-1, keepdim=True) * torch.linspace(1e-3, math.pi, 200).unsqueeze(-1)
    t = w.norm(dim=-1).numpy()
    np.testing.assert_allclose(
        se3.log_exp_jacobian(w).numpy(), np.log(2 * (1 - np.cos(t)) / t**2), atol=1e-9
    )


def test_tangent_gaussian_integrates_to_one_over_so3():
    """Monte Carlo over Haar-uniform rotations: 8 pi^2 E[p(R)] = 1 (the 1/J factor matters)."""
    rng = np.random.default_rng(0)
    n = 200_000
    rot = torch.from_numpy(Rotation.random(n, random_state=rng).as_matrix())
    mean = torch.from_numpy(Rotation.from_rotvec([0.3, -0.5, 1.0]).as_matrix()).expand(n, 3, 3)
    a = torch.tensor([[0.7, 0, 0], [0.1, 0.6, 0], [-0.1, 0.05, 0.65]], dtype=torch.float64)
    tril = torch.block_diag(torch.eye(3, dtype=torch.float64), a).expand(n, 6, 6)
    zero = torch.zeros(n, 3, dtype=torch.float64)
    # translation at its mean contributes exactly (2 pi)^(-3/2) with a unit covariance
    logp = se3.tangent_gaussian_log_prob(zero, rot, zero, mean, tril) + 1.5 * math.log(2 * math.pi)
    integral = 8 * math.pi**2 * float(logp.exp().mean())
    assert integral == pytest.approx(1.0, abs=0.02)  # MC standard error 0.005
    without_jacobian = logp + se3.log_exp_jacobian(roma.rotmat_to_rotvec(mean.mT @ rot))
    assert 8 * math.pi**2 * float(without_jacobian.exp().mean()) < 0.95  # ~0.89


def test_mdn_nll_matches_direct_mixture_density():
    model = small_model()
    x, y = random_poses(64, 3), random_poses(64, 4)
    y[:8] = x[:8]  # unchanged poses: the point mass of a miss
    push = torch.cat([random_poses(64, 5), random_poses(64, 6)], -1)
    mix = model.mixture(x, push)
    move = mix.move_logit.detach().numpy()
    w = mix.weights.detach().numpy()
    dp = Rotation.from_quat(x[:, 3:].numpy()).inv().apply((y[:, :3] - x[:, :3]).numpy())
    dr = Rotation.from_quat(x[:, 3:].numpy()).inv() * Rotation.from_quat(y[:, 3:].numpy())
    expected = np.empty(64)
    for i in range(64):
        terms = []
        for k in range(2):
            m = Rotation.from_matrix(mix.rot[i, k].detach().numpy())
            omega = (m.inv() * dr[i]).as_rotvec()
            xi = np.concatenate([dp[i] - mix.loc[i, k].detach().numpy(), omega])
            cov = (mix.scale_tril[i, k] @ mix.scale_tril[i, k].mT).detach().numpy()
            t = np.linalg.norm(omega)
            log_j = np.log(2 * (1 - np.cos(t)) / t**2)
            terms.append(np.log(w[i, k]) + multivariate_normal(np.zeros(6), cov).logpdf(xi) - log_j)
        log_pi = -np.logaddexp(0.0, -move[i])  # log sigmoid
        expected[i] = log_pi + logsumexp(terms) if i >= 8 else -np.logaddexp(0.0, move[i])
    got = model.log_prob(x, push, y).detach().numpy()
    np.testing.assert_allclose(got, expected, rtol=1e-8, atol=1e-8)
    assert float(model.loss(x, push, y).detach()) == pytest.approx(-expected.mean(), rel=1e-8)


def test_mdn_samples_follow_weights_and_component_covariance():
    x = random_poses(1, 7)
    push = torch.cat([random_poses(1, 8), random_poses(1, 9)], -1)
    n = 40_000
    model = small_model(seed=1)
    s = model.sample(x.expand(n, 7), push, torch.Generator().manual_seed(0))  # [n, 7]
    mix = model.mixture(x, push)
    dp, dr = se3.pose_delta(x.expand(n, 7), s)
    comp = se3.tangent_gaussian_log_prob(
        dp.unsqueeze(1), dr.unsqueeze(1), mix.loc, mix.rot, mix.scale_tril
    )  # [n, K]
    moved = (s != x).any(-1)
    assert float(moved.double().mean()) == pytest.approx(
        float(mix.move_logit.detach().sigmoid()), abs=0.01
    )
    # E_p[responsibility_k] = alpha_k exactly, for any overlap of the components
    resp = (mix.logits.log_softmax(-1) + comp)[moved].softmax(-1).mean(0)
    torch.testing.assert_close(resp, mix.weights[0].detach(), atol=0.01, rtol=0)
    # one component: tangent residuals have mean 0 and covariance L L^T
    one = build_model(replace(SMALL, components=1)).double().eval()
    with torch.no_grad():
        for p in one.net[-1].parameters():
            p.normal_(0.0, 0.05)
    s = one.sample(x.expand(n, 7), push, torch.Generator().manual_seed(1))
    s = s[(s != x).any(-1)]
    mix = one.mixture(x, push)
    dp, dr = se3.pose_delta(x.expand(len(s), 7), s)
    xi = torch.cat([dp - mix.loc[0, 0], roma.rotmat_to_rotvec(mix.rot[0, 0].mT @ dr)], -1)
    cov = (mix.scale_tril[0, 0] @ mix.scale_tril[0, 0].mT).detach()
    scale = float(cov.diagonal().max().sqrt())
    torch.testing.assert_close(
        xi.mean(0), torch.zeros(6, dtype=xi.dtype), atol=0.03 * scale, rtol=0
    )
    torch.testing.assert_close(torch.cov(xi.T), cov, atol=0.05 * scale**2, rtol=0)


def test_seeded_components_start_at_distinct_outcomes():
    model = build_model(SMALL).double()
    n = 100
    initial = random_poses(n, 21)
    tilt = torch.from_numpy(Rotation.from_rotvec([np.pi / 2, 0, 0]).as_matrix())
    dp = torch.tensor([0.0, 0.05, 0.02], dtype=torch.float64).expand(n, 3)
    tilted = torch.arange(n) >= 50  # half the outcomes unchanged, half toppled
    dr = torch.where(tilted.reshape(n, 1, 1), tilt, torch.eye(3, dtype=tilt.dtype))
    final = se3.apply_delta(initial, dp * tilted.unsqueeze(-1), dr)
    # pushes along +y of the object frame: in the canonical half of the mirror symmetry
    push = torch.tensor([0.0, -0.1, 0.05, 0, 0, 0, 1, 0.0, 0.1, 0.05, 0, 0, 0, 1]).double()
    push = push.repeat(n, 1)
    model.fit_normalization(initial, push, final)
    model.seed_components(initial, push, final, torch.Generator().manual_seed(0))
    with torch.no_grad():
        model.net[-1].weight.zero_()  # the outputs are the seeded biases alone
    mix = model.mixture(initial[:1], push[:1])
    torch.testing.assert_close(mix.rot[0, 0], torch.eye(3, dtype=tilt.dtype))
    torch.testing.assert_close(mix.rot[0, 1], tilt)
    torch.testing.assert_close(mix.loc[0], torch.stack([0 * dp[0], dp[0]]))
    # the mirror image of the push (along -y) gets the mirror image of the outcomes
    back = push[:1, [7, 8, 9, 10, 11, 12, 13, 0, 1, 2, 3, 4, 5, 6]]
    mix = model.mixture(initial[:1], back)
    s = torch.tensor([1.0, -1.0, 1.0], dtype=torch.float64)
    torch.testing.assert_close(mix.rot[0, 1], tilt.mT)  # S R_x(90 deg) S = R_x(-90 deg)
    torch.testing.assert_close(mix.loc[0, 1], dp[0] * s)


class _ModelDynamics(Dynamics):
    """The model as stochastic dynamics: state a pose [7], action an object-frame push [14]."""

    def __init__(self, model) -> None:
        self.model = model

    def sample_step(self, x, u, generator=None):
        return self.model.sample(x, u, generator)


def test_sample_broadcasts_for_monte_carlo_chaining():
    model = _ModelDynamics(small_model())
    x0 = random_poses(5, 10).float()  # [particles, 7]
    params = torch.cat([random_poses(6, 11), random_poses(6, 12)], -1).reshape(3, 2, 14).float()
    out = chain_samples(x0, params, model, torch.Generator().manual_seed(0))
    assert out.shape == (3, 3, 5, 7) and out.dtype == torch.float32  # [plans, steps, particles]
    torch.testing.assert_close(out[:, :, :, 3:].norm(dim=-1), torch.ones(3, 3, 5))
    again = chain_samples(x0, params, model, torch.Generator().manual_seed(0))
    assert torch.equal(out, again)
    reg = _ModelDynamics(small_model(spec=ModelSpec(kind="regressor", components=1, hidden=(16,))))
    assert chain_samples(x0.double(), params.double(), reg).shape == (3, 3, 5, 7)


def test_regressor_loss_is_position_l2_plus_geodesic_angle():
    model = small_model(spec=ModelSpec(kind="regressor", components=1, hidden=(16,)))
    x, y = random_poses(20, 13), random_poses(20, 14)
    push = torch.cat([random_poses(20, 15), random_poses(20, 16)], -1)
    pred = model.sample(x, push, None)
    dp_hat, _ = se3.pose_delta(x, pred)
    dp, _ = se3.pose_delta(x, y)
    angle = Rotation.from_quat(pred[:, 3:].numpy()).inv() * Rotation.from_quat(y[:, 3:].numpy())
    pos = (((dp - dp_hat) / model.delta_scale) ** 2).sum(-1).numpy()
    expected = np.mean(pos + angle.magnitude())
    assert float(model.loss(x, push, y).detach()) == pytest.approx(expected, rel=1e-8)


def test_checkpoint_round_trip_uses_safetensors_only(tmp_path: Path, monkeypatch):
    model = small_model().float()
    with torch.no_grad():
        model.input_mean.normal_()
        model.delta_scale.fill_(0.03)
    path = tmp_path / "m.safetensors"
    save_model(model, path)

    def forbidden(*args, **kwargs):
        raise AssertionError("loading a checkpoint must not unpickle")

    monkeypatch.setattr(torch, "load", forbidden)
    monkeypatch.setattr(pickle, "loads", forbidden)
    monkeypatch.setattr(pickle, "load", forbidden)
    loaded = load_model(path, kind="mdn")
    assert isinstance(loaded, MixtureDensityNetwork) and loaded.spec == model.spec
    x = random_poses(8, 17).float()
    push = torch.cat([random_poses(8, 18), random_poses(8, 19)], -1).float()
    y = random_poses(8, 20).float()
    assert torch.equal(loaded.log_prob(x, push, y), model.log_prob(x, push, y))


def test_checkpoint_bytes_do_not_depend_on_the_metadata_order(tmp_path: Path):
    """safetensors writes the metadata in a per-process hash order; the saved file has its
    header keys sorted, so the same model gives the same bytes (and card checksum)."""
    import json

    from safetensors.torch import load as st_load

    model = small_model().float()
    path = tmp_path / "m.safetensors"
    save_model(model, path)
    data = path.read_bytes()
    size = int.from_bytes(data[:8], "little")
    header = json.loads(data[8 : 8 + size])
    meta = header["__metadata__"]
    assert list(meta) == sorted(meta) and list(header) == sorted(header)
    # the same contents with the metadata in the other order: a different file, one canonical form
    shuffled = {**header, "__metadata__": dict(reversed(list(meta.items())))}
    text = json.dumps(shuffled, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)
    other = len(text).to_bytes(8, "little") + text + data[8 + size :]
    assert other != data and canonical_header(other) == data
    tensors, again = st_load(other), st_load(data)
    assert tensors.keys() == again.keys()
    assert all(torch.equal(tensors[k], again[k]) for k in tensors)


def test_checkpoint_of_another_architecture_is_named(tmp_path: Path):
    reg = small_model(spec=ModelSpec(kind="regressor", components=1, hidden=(16,))).float()
    path = tmp_path / "reg.safetensors"
    save_model(reg, path)
    with pytest.raises(ValueError, match=r"reg\.safetensors holds a regressor model"):
        load_model(path, kind="mdn")
    # tensors that do not fit the declared architecture
    mdn = small_model().float()
    bad = tmp_path / "bad.safetensors"
    meta = {
        "format": CHECKPOINT_FORMAT,
        "spec": json.dumps({**vars(SMALL), "components": 3}),
    }
    save_file({k: v.contiguous() for k, v in mdn.state_dict().items()}, str(bad), metadata=meta)
    digest = hashlib.sha256(bad.read_bytes()).hexdigest()
    bad.with_suffix(".json").write_text(json.dumps({"weights_sha256": digest}))
    with pytest.raises(ValueError, match=r"bad\.safetensors does not match its architecture"):
        load_model(bad)
    foreign = tmp_path / "foreign.safetensors"
    save_file({"w": torch.zeros(2)}, str(foreign))
    with pytest.raises(ValueError, match=r"foreign\.safetensors is not a skillplan-push-model/2"):
        load_model(foreign)
    pickled = tmp_path / "pickled.safetensors"
    torch.save(mdn.state_dict(), pickled)
    with pytest.raises(ValueError, match=r"pickled\.safetensors is not a readable safetensors"):
        load_model(pickled)
    with pytest.raises(ValueError, match="does not exist"):
        load_model(tmp_path / "missing.safetensors")


def test_spec_validation():
    with pytest.raises(ValueError, match="unknown model 'gp'"):
        ModelSpec(kind="gp")
    with pytest.raises(ValueError, match="components must be a positive integer"):
        ModelSpec(components=0)
    with pytest.raises(ValueError, match="regressor has no components"):
        ModelSpec(kind="regressor", components=2)
    with pytest.raises(ValueError, match="hidden"):
        replace(SMALL, hidden=(0,))


def test_shipped_model_loads_and_matches_its_card():

    from skillplan.skills.objects.contact import hull_planes
    from skillplan.skills.objects.geometry import ObjectGeometry
    from skillplan.skills.sim.scene import SceneConfig

    path = DATA / "models" / "push-mdn3.safetensors"
    card = json.loads(path.with_suffix(".json").read_text())
    model = load_model(path, kind="mdn")
    assert model.spec.components == 3 and model.spec.hidden == (256, 256)
    assert card["model"] == "mdn" and card["components"] == 3
    assert card["format"] == CHECKPOINT_FORMAT
    assert len(card["dataset"]["manifest_sha256"]) == 64
    assert card["commands"]["train"].startswith("skillplan train ")
    assert card["commands"]["collect"].startswith("skillplan collect ")
    # made for the shipped bottle, with its hull in the clearance feature
    scene = SceneConfig()
    geometry = ObjectGeometry.load(scene.object)
    # (the card predates object files: its object is the bottle's dimensions)
    assert card["object"]["name"] == "bottle"
    assert card["object"]["mesh_sha256"] == geometry.digest
    assert card["object"]["spec"]["mass"] == geometry.mass
    planes = torch.from_numpy(hull_planes(geometry, scene.pusher_radius)).float()
    assert torch.equal(model.hull_planes, planes) and model.mirror
    # the card's App. E.3 Must-show: both outcomes of middle pushes, the simulator's rate
    fresh = card["middle_fresh"]
    assert fresh["pushes"] >= 100 and fresh["sim_repeats"] >= 10
    assert min(fresh["mode_weights"]["upright"], fresh["mode_weights"]["lying"]) >= 0.2
    assert abs(fresh["topple_frac"] - fresh["sim_topple_freq"]) <= 0.1
