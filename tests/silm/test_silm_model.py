"""Shapes, masking, radius, causality and permutation equivariance of the SILM network."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch
from silmhelpers import random_batch

from silm.config import SILMConfig
from silm.features import node_features, rotate_batch
from silm.model import SILM, compile_for_inference
from silm.traced import trace_for_inference

CFG = SILMConfig(dropout=0.0)


@pytest.fixture(scope="module")
def model() -> SILM:
    torch.manual_seed(0)
    return SILM(CFG).eval()


def test_output_shapes(model: SILM) -> None:
    out = model(random_batch(b=2, n=5))
    assert out.loc.shape == (2, 5, 6, 6, 2)
    assert out.scale.shape == (2, 5, 6, 6, 2)
    assert out.logits.shape == (2, 5, 6)
    assert bool((out.scale > 0).all())


@pytest.mark.parametrize("use_si", [True, False])
def test_masked_steps_carry_no_information(use_si: bool) -> None:
    torch.manual_seed(1)
    m = SILM(CFG.replace(use_si=use_si)).eval()
    batch = random_batch(n=4)
    valid = batch.valid.clone()
    valid[0, 1, :2] = False  # agent 1 misses its two oldest steps
    valid[1, 2, 3] = False  # a gap
    a = batch.replace(valid=valid)
    noisy = {name: getattr(a, name).clone() for name in ("xy", "vel", "yaw", "kp_xyz", "kp_conf")}
    for name, x in noisy.items():
        mask = ~valid
        while mask.dim() < x.dim():
            mask = mask.unsqueeze(-1)
        noisy[name] = torch.where(mask, x + 100.0 * torch.rand_like(x), x)
    b = a.replace(**noisy)
    with torch.no_grad():
        assert torch.allclose(m(a).loc, m(b).loc, atol=1e-4)


def test_keypoints_absent_still_predicts(model: SILM) -> None:
    batch = random_batch()
    out = model(batch.replace(kp_conf=torch.zeros_like(batch.kp_conf)))
    assert bool(torch.isfinite(out.loc).all())


def test_local_encoder_ignores_agents_beyond_radius(model: SILM) -> None:
    torch.manual_seed(2)
    z = torch.randn(1, 3, 5, 2 * CFG.hidden_dim)
    xy = torch.zeros(1, 3, 5, 2)
    xy[0, 1, :, 0] = 10.0  # within 40 m of agent 0
    xy[0, 2, :, 0] = 41.0  # beyond
    valid = torch.ones(1, 3, 5, dtype=torch.bool)
    with torch.no_grad():
        base = model.local(z, xy, valid)[0, 0]
        z_far = z.clone()
        z_far[0, 2] += 5.0
        assert torch.allclose(model.local(z_far, xy, valid)[0, 0], base, atol=1e-5)
        z_near = z.clone()
        z_near[0, 1] += 5.0
        assert not torch.allclose(model.local(z_near, xy, valid)[0, 0], base, atol=1e-3)


def test_temporal_causal_mask(model: SILM) -> None:
    torch.manual_seed(3)
    z = torch.randn(1, 3, 5, 2 * CFG.hidden_dim)
    xy = torch.randn(1, 3, 5, 2)
    valid = torch.ones(1, 3, 5, dtype=torch.bool)
    with torch.no_grad():
        base = model.local(z, xy, valid)
        z2 = z.clone()
        z2[:, :, 3:] += 3.0  # change the later steps
        xy2 = xy.clone()
        xy2[:, :, 3:] += 7.0
        out = model.local(z2, xy2, valid)
    assert torch.allclose(out[:, :, :3], base[:, :, :3], atol=1e-5)
    assert not torch.allclose(out[:, :, 3:], base[:, :, 3:], atol=1e-3)


def test_node_features_causal() -> None:
    batch = random_batch()
    xy = batch.xy.clone()
    xy[..., 4, :] += 5.0
    a = node_features(batch, CFG)
    b = node_features(batch.replace(xy=xy), CFG)
    assert torch.allclose(a[..., :4, :], b[..., :4, :])


def test_permutation_equivariance(model: SILM) -> None:
    batch = random_batch(b=1, n=7)
    perm = torch.tensor([3, 0, 6, 1, 5, 2, 4])
    permuted = batch.replace(
        **{
            name: getattr(batch, name)[:, perm]
            for name in (
                "agent_class",
                "xy",
                "vel",
                "yaw",
                "valid",
                "kp_xyz",
                "kp_conf",
                "fut_xy",
                "fut_valid",
                "scored",
                "agent_mask",
            )
        }
    )
    with torch.no_grad():
        a, b = model(batch), model(permuted)
    assert torch.allclose(a.loc[:, perm], b.loc, atol=1e-4)
    assert torch.allclose(a.logits[:, perm], b.logits, atol=1e-4)


def test_padding_agents_do_not_change_real_ones(model: SILM) -> None:
    batch = random_batch(b=1, n=4)
    padded = random_batch(b=1, n=6, seed=5)
    mask = torch.tensor([[True] * 4 + [False] * 2])
    fields = ("agent_class", "xy", "vel", "yaw", "valid", "kp_xyz", "kp_conf")
    merged = padded.replace(
        agent_mask=mask,
        **{
            name: torch.cat([getattr(batch, name), getattr(padded, name)[:, 4:]], dim=1)
            for name in fields
        },
    )
    with torch.no_grad():
        assert torch.allclose(model(batch).loc, model(merged).loc[:, :4], atol=1e-4)


@pytest.mark.parametrize("use_si", [True, False])
def test_agent_frame_makes_outputs_rotation_equivariant(use_si: bool) -> None:
    """Rotating the scene rotates every predicted path and leaves scales and logits alone."""
    torch.manual_seed(1)
    net = SILM(CFG.replace(use_si=use_si, scene_frame_classes=())).eval()
    batch = random_batch(b=2, n=6)
    angle = torch.tensor([0.7, -2.1])
    with torch.no_grad():
        out, turned = net(batch), net(rotate_batch(batch, angle))
    c, s = torch.cos(angle).view(2, 1, 1, 1), torch.sin(angle).view(2, 1, 1, 1)
    lx, ly = out.loc[..., 0], out.loc[..., 1]
    expected = torch.stack([c * lx - s * ly, s * lx + c * ly], dim=-1)
    torch.testing.assert_close(turned.loc, expected, atol=2e-4, rtol=1e-4)
    torch.testing.assert_close(turned.scale, out.scale, atol=2e-4, rtol=1e-4)
    torch.testing.assert_close(turned.logits, out.logits, atol=2e-4, rtol=1e-4)


def test_scene_frame_model_is_not_rotation_equivariant() -> None:
    """The check above can fail: without agent frames the network sees absolute headings."""
    torch.manual_seed(1)
    net = SILM(CFG.replace(agent_frame=False)).eval()
    batch = random_batch(b=1, n=6)
    with torch.no_grad():
        a, b = net(batch), net(rotate_batch(batch, torch.tensor([1.3])))
    assert not torch.allclose(a.logits, b.logits, atol=1e-3)


def test_scene_frame_classes_stay_in_the_scene_frame() -> None:
    """A pedestrian-only scene with pedestrians in the scene frame is not rotation invariant."""
    torch.manual_seed(1)
    batch = random_batch(b=1, n=6)
    batch = batch.replace(agent_class=torch.full_like(batch.agent_class, 2))
    turned = rotate_batch(batch, torch.tensor([1.3]))
    for classes, invariant in (((), True), ((2,), False)):
        net = SILM(CFG.replace(scene_frame_classes=classes)).eval()
        with torch.no_grad():
            a, b = net(batch), net(turned)
        assert torch.allclose(a.logits, b.logits, atol=2e-4) is invariant


def test_config_from_old_checkpoint_keeps_the_scene_frame() -> None:
    data = CFG.to_dict()
    del data["agent_frame"], data["scene_frame_classes"]
    assert SILMConfig.from_dict(data).agent_frame is False
    assert SILMConfig.from_dict(data).scene_frame_classes == ()
    assert SILMConfig.from_dict(CFG.to_dict()).agent_frame is True
    assert SILMConfig.from_dict(CFG.to_dict()).scene_frame_classes == (2,)


def test_local_encoder_last_only_matches_the_full_output(model: SILM) -> None:
    batch = random_batch(b=2, n=5)
    valid = batch.valid & batch.agent_mask.unsqueeze(-1)
    z = torch.randn(2, 5, batch.valid.shape[-1], 2 * CFG.hidden_dim)
    with torch.no_grad():
        full = model.local(z, batch.xy, valid, batch.yaw[:, :, -1])
        last = model.local(z, batch.xy, valid, batch.yaw[:, :, -1], last_only=True)
    assert last.shape == (2, 5, 1, CFG.hidden_dim)
    torch.testing.assert_close(last[:, :, 0], full[:, :, -1], atol=1e-5, rtol=1e-5)


def _reference_neighbour_attention(
    enc: torch.nn.Module, z: torch.Tensor, xy: torch.Tensor, valid: torch.Tensor, yaw: torch.Tensor
) -> torch.Tensor:
    """Eqs. 6-8's neighbour attention written out pair by pair (r_ij in agent i's frame)."""
    b, t, n, c = z.shape
    h, e = enc.heads, c // enc.heads
    # a masked step attends to nothing: its output is the two output layers' biases
    out = (enc.out(torch.zeros(c)) + enc.rel_value(torch.zeros(2 * h))).expand(b, t, n, c).clone()
    q, k, v = (p.view(b, t, n, h, e) for p in enc.qkv(z).chunk(3, dim=-1))
    u = enc.direction(z).view(b, t, n, h, 2)
    scale_m = enc.cfg.pos_scale_m
    for bi in range(b):
        for ti in range(t):
            for i in range(n):
                if not valid[bi, ti, i]:
                    continue
                cy, sy = torch.cos(yaw[bi, i]), torch.sin(yaw[bi, i])
                r = (xy[bi, ti] - xy[bi, ti, i]) / scale_m  # [N, 2] scene axes
                dist = r.norm(dim=-1)
                r_a = torch.stack([cy * r[:, 0] + sy * r[:, 1], cy * r[:, 1] - sy * r[:, 0]], -1)
                keep = (dist <= enc.cfg.radius_m / scale_m) & valid[bi, ti]
                keep[i] = True
                bias = enc.dist_bias(dist.unsqueeze(-1))  # [N, H]
                logits = torch.einsum("nhe,he->nh", k[bi, ti], q[bi, ti, i]) / e**0.5  # [N, H]
                logits = logits + r_a @ u[bi, ti, i].T + bias
                a = torch.softmax(logits[keep], dim=0)  # [n_keep, H]
                agg = (a.unsqueeze(-1) * v[bi, ti][keep]).sum(0).reshape(c)
                agg_rel = (a.unsqueeze(-1) * r_a[keep].unsqueeze(1)).sum(0).reshape(2 * h)
                out[bi, ti, i] = enc.out(agg) + enc.rel_value(agg_rel)
    return out


def test_neighbour_attention_matches_the_pairwise_reference(model: SILM) -> None:
    batch = random_batch(b=2, n=7, spread_m=30.0)  # some pairs beyond gamma = 40 m
    valid = batch.valid.clone()
    valid[0, 2, 1:3] = False
    z = torch.randn(2, batch.valid.shape[-1], 7, 2 * CFG.hidden_dim)
    xy, yaw = batch.xy.transpose(1, 2), batch.yaw[:, :, -1]
    enc = model.local
    with torch.no_grad():
        fast = enc.neighbour_attention(z, xy, valid.transpose(1, 2), yaw)
        ref = _reference_neighbour_attention(enc, z, xy, valid.transpose(1, 2), yaw)
    torch.testing.assert_close(fast, ref, atol=2e-5, rtol=1e-4)
    dist = (xy.unsqueeze(-2) - xy.unsqueeze(-3)).norm(dim=-1)
    assert bool((dist > CFG.radius_m).any()), "the case must include removed edges"


def test_pruned_distance_bias_is_the_same_function_within_gamma() -> None:
    torch.manual_seed(1)
    enc = SILM(CFG).local
    with torch.no_grad():  # kinks below zero, inside (0, gamma) and beyond, both slope signs
        first = enc.dist_bias[0]
        slopes = [-2.0, -1.0, -0.5, 0.5, 1.0, 2.0, 0.0, 1.5]
        first.weight.copy_(torch.tensor(slopes * 2).view(16, 1))
        first.bias.copy_(torch.tensor([3.0, 1.0, -1.0, -1.0, 2.0, -5.0, 1.0, -12.0] * 2))
        pruned = enc.pruned_dist_bias()
        d = torch.linspace(0.0, CFG.radius_m / CFG.pos_scale_m, 4001).unsqueeze(-1)
        torch.testing.assert_close(pruned(d), enc.dist_bias(d), atol=1e-5, rtol=1e-5)
    hidden = pruned[0].out_features
    assert 1 < hidden < 16, hidden
    beyond = torch.tensor([[CFG.radius_m / CFG.pos_scale_m * 3]])
    assert not torch.allclose(pruned(beyond), enc.dist_bias(beyond)), "pruning must drop units"


def test_inference_copy_gives_the_same_outputs(model: SILM) -> None:
    batch = random_batch(b=2, n=6, spread_m=30.0)
    fast = model.for_inference()
    with torch.no_grad():
        a, b = model(batch), fast(batch)
    torch.testing.assert_close(b.loc, a.loc, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(b.logits, a.logits, atol=1e-4, rtol=1e-4)
    assert fast.local.dist_bias[0].out_features <= model.local.dist_bias[0].out_features
    assert not any(p.requires_grad for p in fast.parameters())


@pytest.mark.skipif(
    shutil.which("g++") is None and shutil.which("c++") is None,
    reason="torch.compile's CPU backend needs a C++ compiler",
)
def test_compiled_inference_matches_eager(model: SILM) -> None:
    batch = random_batch(b=1, n=6, spread_m=30.0)
    compiled = compile_for_inference(model)
    with torch.inference_mode():
        want, got = model(batch), compiled(batch)
    torch.testing.assert_close(got.loc, want.loc, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(got.logits, want.logits, atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize(
    "cfg",
    [CFG, CFG.replace(use_si=False), CFG.replace(agent_frame=False, scene_frame_classes=())],
    ids=["silm", "no-si", "scene-frame"],
)
def test_traced_inference_matches_eager_for_any_shape(cfg: SILMConfig) -> None:
    """Traced once on a small example, the model gives the eager outputs on other shapes."""
    torch.manual_seed(1)
    model = SILM(cfg).eval()
    traced = trace_for_inference(model)
    fast = model.for_inference()
    for b, n, seed in [(1, 1, 0), (3, 7, 1), (2, 40, 2), (5, 2, 3)]:
        batch = random_batch(b=b, n=n, seed=seed, spread_m=30.0)
        valid = batch.valid.clone()
        valid[0, 0, :2] = False  # a track younger than the history
        mask = batch.agent_mask.clone()
        mask[-1, -1] = n == 1  # the last scene's last slot is padding (unless alone)
        batch = batch.replace(valid=valid, agent_mask=mask, scored=mask)
        with torch.inference_mode():
            want, got = fast(batch), traced(batch)
        for name in ("loc", "scale", "logits", "scale_yaw"):
            w, g = getattr(want, name), getattr(got, name)
            assert (w is None) == (g is None), name
            if w is not None:
                torch.testing.assert_close(g, w, atol=1e-6, rtol=1e-6, msg=f"{name} {b}x{n}")


def test_traced_pose_rows_and_forward_with_pose_match_eager() -> None:
    """The SI module on rows, and the forward pass given its output, traced: the eager
    values; and the forward pass given the rows' output equals the one computing it."""
    torch.manual_seed(3)
    model = SILM(CFG).eval()
    traced = trace_for_inference(model)
    fast = model.for_inference()
    for b, n, seed in [(1, 1, 0), (3, 7, 1), (2, 40, 2)]:
        batch = random_batch(b=b, n=n, seed=seed, spread_m=30.0)
        valid = batch.valid.clone()
        valid[0, 0, :2] = False
        batch = batch.replace(valid=valid)
        t = batch.valid.shape[2]
        # every step as a row, in the scene frame (float32) and in float64
        rows = (
            batch.xy.reshape(-1, 2),
            batch.yaw.reshape(-1),
            batch.kp_xyz.reshape(-1, 9, 3),
            batch.kp_conf.reshape(-1, 9),
            batch.agent_class[:, :, None].expand(b, n, t).reshape(-1),
        )
        rows64 = tuple(r.double() if r.is_floating_point() else r for r in rows)
        valid = batch.valid.reshape(-1, 1)
        with torch.inference_mode():
            want_rows = fast.pose_rows(*rows) * valid  # invalid steps: zero in the model
            torch.testing.assert_close(
                traced.pose_rows(*rows64) * valid, want_rows, atol=1e-5, rtol=1e-5
            )
            torch.testing.assert_close(
                want_rows.view(b, n, t, -1), fast.batch_pose(batch), atol=1e-6, rtol=1e-6
            )
            z_pose = want_rows.view(b, n, t, -1)
            full = fast(batch)
            for out in (fast(batch, z_pose), traced(batch, z_pose)):
                torch.testing.assert_close(out.loc, full.loc, atol=1e-5, rtol=1e-5)
                torch.testing.assert_close(out.logits, full.logits, atol=1e-5, rtol=1e-5)
    no_si = trace_for_inference(SILM(CFG.replace(use_si=False)).eval())
    assert not no_si.has_pose


def test_traced_models_are_cached_by_checkpoint_and_source(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from silm import traced as tr

    monkeypatch.setenv("SILM_CACHE_DIR", str(tmp_path / "cache"))
    torch.manual_seed(2)
    model = SILM(CFG).eval()
    batch = random_batch(b=2, n=5, seed=4)
    want = model.for_inference()(batch)
    calls: list[int] = []
    trace = tr._trace
    monkeypatch.setattr(tr, "_trace", lambda m: calls.append(1) or trace(m))
    first = tr.load_or_trace(model, "a" * 64)
    assert len(calls) == 1 and len(list((tmp_path / "cache").glob("*.pt"))) == 1
    second = tr.load_or_trace(model, "a" * 64)  # from the cache: not traced again
    assert len(calls) == 1
    for fn in (first, second):
        torch.testing.assert_close(fn(batch).loc, want.loc, atol=1e-6, rtol=1e-6)
    tr.load_or_trace(model, "b" * 64)  # another checkpoint: another entry
    assert len(calls) == 2 and len(list((tmp_path / "cache").glob("*.pt"))) == 2
    monkeypatch.setattr(tr, "source_digest", lambda: "other source")
    tr.load_or_trace(model, "a" * 64)  # changed network code: traced again
    assert len(calls) == 3
    for f in (tmp_path / "cache").glob("*.pt"):  # a damaged entry: traced again, no error
        f.write_bytes(b"not a zip")
    tr.load_or_trace(model, "a" * 64)
    assert len(calls) == 4
    monkeypatch.setenv("SILM_CACHE_DIR", "")  # no cache
    tr.load_or_trace(model, "a" * 64)
    assert len(calls) == 5
