"""The models' input features: SE(2) invariance and the push segment's hull clearance."""

from __future__ import annotations

import numpy as np
import pytest
import roma
import torch

from skillplan.skills.model import se3
from skillplan.skills.model.features import FEATURE_NAMES, NUM_FEATURES
from skillplan.skills.model.networks import ModelSpec, build_model
from skillplan.skills.objects.contact import hull_planes, segment_clearance
from skillplan.skills.objects.geometry import ObjectGeometry
from skillplan.skills.sim.noop import SweptVolumeCheck
from skillplan.skills.sim.sampling import PushSampling, push_seed, sample_push

GEOMETRY = ObjectGeometry.load()


def exact_clearance(planes: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """min over [0, 1] of a max of lines: attained at an end or where two lines cross."""
    alpha = a @ planes[:, :3].T - planes[:, 3]  # [N, F]
    beta = (b - a) @ planes[:, :3].T
    out = np.empty(len(a))
    for k in range(len(a)):
        al, be = alpha[k], beta[k]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (al[None, :] - al[:, None]) / (be[:, None] - be[None, :])
        t = np.concatenate([[0.0, 1.0], t[(t > 0) & (t < 1)]])
        out[k] = (al[None, :] + t[:, None] * be[None, :]).max(-1).min()
    return out


def data_segments(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Nominal push segments of the data's push distribution, in the object frame."""
    starts, ends = [], []
    for i in range(n):
        p = sample_push(push_seed(seed, i), GEOMETRY, PushSampling(), 0.01)
        a, b = p.object_frame()
        starts.append(a[:3])
        ends.append(b[:3])
    return np.array(starts), np.array(ends)


def test_hull_planes_contain_the_hull_and_inflate():
    planes = hull_planes(GEOMETRY)
    side = GEOMETRY.hull_vertices @ planes[:, :3].T - planes[:, 3]  # [V, F]
    assert side.max() < 1e-9  # every vertex on or inside every plane
    assert np.all(np.abs(side).min(0) < 1e-9)  # every plane touches the hull
    np.testing.assert_allclose(np.linalg.norm(planes[:, :3], axis=1), 1.0)
    np.testing.assert_allclose(hull_planes(GEOMETRY, 0.01)[:, 3], planes[:, 3] + 0.01)
    with pytest.raises(ValueError, match="inflate"):
        hull_planes(GEOMETRY, -0.01)


def test_segment_clearance_is_the_exact_minimum():
    a, b = data_segments(400, seed=11)
    rng = np.random.default_rng(0)  # and arbitrary segments, inside, through and beside
    lift = np.array([0.0, 0.0, 0.1])
    a = np.concatenate([a, rng.normal(0.0, 0.1, (200, 3)) + lift])
    b = np.concatenate([b, rng.normal(0.0, 0.1, (200, 3)) + lift])
    planes = hull_planes(GEOMETRY, 0.01)
    got = segment_clearance(torch.from_numpy(planes), torch.from_numpy(a), torch.from_numpy(b))
    np.testing.assert_allclose(got.numpy(), exact_clearance(planes, a, b), rtol=0, atol=1e-12)
    # a point on the hull's bottom face, inside by 1 mm: clearance -1 mm (the bottom plane)
    inside = torch.tensor([[0.0, 0.0, 0.001]], dtype=torch.float64)
    c = segment_clearance(torch.from_numpy(hull_planes(GEOMETRY)), inside, inside)
    assert float(c) == pytest.approx(-0.001, abs=1e-12)


def test_positive_clearance_certifies_a_miss_and_negative_mostly_a_hit():
    """Against FCL's capsule test (the simulator's skip test): the plane bound never
    exceeds the true distance, so clearance > 0 is always a miss."""
    a, b = data_segments(1500, seed=12)
    radius = 0.012
    check = SweptVolumeCheck(GEOMETRY, radius)
    planes = torch.from_numpy(hull_planes(GEOMETRY, radius))
    c = segment_clearance(planes, torch.from_numpy(a), torch.from_numpy(b)).numpy()
    hits = np.array([check.hits_local(x, y) for x, y in zip(a, b, strict=True)])
    assert 0.5 < hits.mean() < 0.9  # both kinds are there
    assert not np.any((c > 1e-9) & hits)
    assert np.mean((c < 0) & ~hits) < 0.03  # the bound is loose only near hull edges
    assert np.all(c[(c < 0) & ~hits] > -0.005)


def test_segment_clearance_validates_planes():
    with pytest.raises(ValueError, match=r"planes must be \[F, 4\]"):
        segment_clearance(torch.zeros(5, 3), torch.zeros(3), torch.ones(3))


def planar_motion(pose: torch.Tensor, shift: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """The same poses translated by ``shift`` [N, 2] in the plane and turned by ``yaw`` about z."""
    turn = roma.rotvec_to_unitquat(torch.nn.functional.pad(yaw.unsqueeze(-1), (2, 0)))
    quat = roma.quat_product(turn, pose[:, 3:])
    pos = roma.quat_action(turn, pose[:, :3], is_normalized=True)
    pos = pos + torch.nn.functional.pad(shift, (0, 1))
    return torch.cat([pos, quat], -1)


@pytest.mark.parametrize("kind", ["mdn", "regressor"])
def test_outputs_are_invariant_to_planar_motion_of_the_initial_pose(kind: str):
    torch.manual_seed(0)
    model = build_model(ModelSpec(kind=kind, components=2 if kind == "mdn" else 1)).eval()
    with torch.no_grad():
        for p in model.net.parameters():
            p.normal_(0.0, 0.3)  # outputs that depend strongly on every feature
        model.input_std.fill_(0.05)
    n = 256
    g = torch.Generator().manual_seed(1)
    initial = torch.cat([torch.rand(n, 3, generator=g) * 0.3, roma.random_unitquat(n)], -1)
    push = torch.cat(
        [
            torch.randn(n, 3, generator=g) * 0.1,
            roma.random_unitquat(n),
            torch.randn(n, 3, generator=g) * 0.1,
            roma.random_unitquat(n),
        ],
        -1,
    )
    moved = planar_motion(
        initial, torch.randn(n, 2, generator=g) * 2.0, (torch.rand(n, generator=g) - 0.5) * 6.28
    )
    assert not torch.allclose(moved, initial)
    with torch.no_grad():
        a, b = model(initial, push), model(moved, push)
    for x, y in zip(a, b, strict=True):
        torch.testing.assert_close(x, y, atol=2e-4, rtol=1e-4)
    # the features see the yaw nowhere, but they do see a tilt (a different resting pose)
    tilt = planar_motion(initial, torch.zeros(n, 2), torch.zeros(n))
    tilt[:, 3:] = roma.quat_product(
        roma.rotvec_to_unitquat(torch.tensor([0.3, 0.0, 0.0])), initial[:, 3:]
    )
    assert not torch.allclose(
        model.features(tilt, push)[0], model.features(initial, push)[0], atol=1e-3
    )


def test_feature_names_match_the_feature_map():
    model = build_model(ModelSpec(kind="mdn", components=2, hidden=(8,)))
    pose = torch.tensor([0.7, 0.1, 0.0, 0.0, 0.0, 0.0, 1.0])
    start = torch.tensor([-0.07, 0.0, 0.05, 0.0, 0.0, 0.0, 1.0])
    end = torch.tensor([0.05, 0.0, 0.05, 0.0, 0.0, 0.0, 1.0])
    x, flip = model.features(pose, torch.cat([start, end]))
    assert not flip
    assert x.shape == (NUM_FEATURES,) == (len(FEATURE_NAMES),)
    named = dict(zip(FEATURE_NAMES, x.tolist(), strict=True))
    assert named["z"] == 0.0 and named["up_z"] == pytest.approx(1.0)
    assert named["start_x"] == pytest.approx(-0.07) and named["end_x"] == pytest.approx(0.05)
    # through the upright bottle's body at 5 cm: deep inside the hull inflated by 1 cm
    assert named["clearance"] < -0.02


def mirror_configuration(initial: torch.Tensor, push: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """The mirror image ``y -> -y`` of the object frame: initial pose ``S_w R S``, push ``S p``."""
    s = torch.tensor([1.0, -1.0, 1.0], dtype=initial.dtype)
    pos, rot = se3.pose_to_matrix(initial)
    rot = s.unsqueeze(-1) * rot * s  # S_w R S with S_w = S: a proper rotation, same up
    mirrored = torch.cat([pos * s, roma.rotmat_to_unitquat(rot)], -1)
    parts = []
    for pose in (push[..., :7], push[..., 7:]):
        p, r = se3.pose_to_matrix(pose)
        parts += [p * s, roma.rotmat_to_unitquat(s.unsqueeze(-1) * r * s)]
    return mirrored, torch.cat(parts, -1)


def test_mdn_is_equivariant_under_the_bottles_mirror_symmetry():
    torch.manual_seed(2)
    model = build_model(ModelSpec(kind="mdn", components=2)).double().eval()
    assert model.mirror  # the bottle's hull is symmetric under y -> -y
    with torch.no_grad():
        for p in model.net.parameters():
            p.normal_(0.0, 0.1)
    n = 200
    g = torch.Generator().manual_seed(3)
    initial = torch.cat(
        [
            torch.rand(n, 3, generator=g, dtype=torch.float64) * 0.3,
            roma.random_unitquat(n, dtype=torch.float64),
        ],
        -1,
    )
    push = torch.cat(
        [
            torch.randn(n, 3, generator=g, dtype=torch.float64) * 0.1,
            roma.random_unitquat(n, dtype=torch.float64),
            torch.randn(n, 3, generator=g, dtype=torch.float64) * 0.1,
            roma.random_unitquat(n, dtype=torch.float64),
        ],
        -1,
    )
    m_initial, m_push = mirror_configuration(initial, push)
    flips = model.features(initial, push)[1]
    assert 0.2 < float(flips.double().mean()) < 0.8  # both halves are exercised
    assert torch.equal(model.features(m_initial, m_push)[1], ~flips)
    with torch.no_grad():
        a, b = model.mixture(initial, push), model.mixture(m_initial, m_push)
    s = torch.tensor([1.0, -1.0, 1.0], dtype=torch.float64)
    t = torch.cat([s, -s])
    torch.testing.assert_close(b.logits, a.logits)
    torch.testing.assert_close(b.move_logit, a.move_logit)
    torch.testing.assert_close(b.loc, a.loc * s)
    torch.testing.assert_close(b.rot, s.unsqueeze(-1) * a.rot * s)
    torch.testing.assert_close(b.scale_tril, t.unsqueeze(-1) * a.scale_tril * t)
    # and the density of mirrored outcomes is the same (|det| of the mirror is 1)
    final = model.sample(initial, push, torch.Generator().manual_seed(4))
    dp, dr = se3.pose_delta(initial, final)
    m_final = se3.apply_delta(m_initial, dp * s, s.unsqueeze(-1) * dr * s)
    moved = (final != initial).any(-1, keepdim=True)
    assert 0 < float(moved.double().mean()) < 1
    m_final = torch.where(moved, m_final, m_initial)  # a miss stays exactly in place
    with torch.no_grad():
        torch.testing.assert_close(
            model.log_prob(m_initial, m_push, m_final), model.log_prob(initial, push, final)
        )


def test_shipped_model_is_insensitive_to_a_small_tilt_of_the_initial_pose():
    """A resting pose tilted by 0.5 degrees (a bottle that has just toppled, or a chained
    prediction) gets nearly the same prediction: no feature is standardised by the
    (numerically zero) spread of the exactly resting poses in the data."""
    from skillplan.skills.model.checkpoint import load_model
    from skillplan.skills.plan.solve import DEFAULT_MODEL

    model = load_model(DEFAULT_MODEL)
    rng = np.random.default_rng(0)
    pushes = [sample_push(push_seed(3, i), GEOMETRY, PushSampling(), 0.01) for i in range(200)]
    initial = torch.tensor(np.stack([p.initial_pose for p in pushes]))
    push = torch.tensor(np.stack([np.concatenate(p.object_frame()) for p in pushes]))
    axis = np.c_[rng.normal(size=(200, 2)), np.zeros(200)]
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    tilt = roma.rotvec_to_unitquat(torch.tensor(axis * np.deg2rad(0.5)))
    tilted = torch.cat([initial[:, :3], roma.quat_product(tilt, initial[:, 3:])], -1)
    # the push is the same in the world, so it is re-expressed in the tilted object frame
    rot = roma.unitquat_to_rotmat(initial[:, 3:])
    rot_t = roma.unitquat_to_rotmat(tilted[:, 3:])

    def moved(p):
        return (rot_t.mT @ (rot @ p.unsqueeze(-1))).squeeze(-1)

    q_push = roma.quat_product(
        roma.quat_conjugation(tilted[:, 3:]), roma.quat_product(initial[:, 3:], push[:, 3:7])
    )
    push_t = torch.cat([moved(push[:, :3]), q_push, moved(push[:, 7:10]), q_push], -1)
    a = model.mixture(initial.float(), push.float())
    b = model.mixture(tilted.float(), push_t.float())
    heavy = a.weights > 0.2
    shift = (a.loc - b.loc).norm(dim=-1)[heavy]
    assert float(shift.quantile(0.9)) < 0.01  # metres
    assert float((a.weights - b.weights).abs().quantile(0.9)) < 0.1
