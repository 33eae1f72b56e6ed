"""The attention primitives against their textbook forms."""

from __future__ import annotations

import torch

from silm.layers.attention import MultiHeadAttention, masked_exp, masked_softmax, weighted_mean


def test_weighted_mean_is_softmax_times_values() -> None:
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(3, 4, 9, 9, generator=g) * 3.0
    mask = torch.rand(3, 4, 9, 9, generator=g) > 0.3
    mask[0, 0, 2] = False  # a query without a key gives zeros
    values = torch.randn(3, 4, 9, 8, generator=g)
    out = weighted_mean(masked_exp(logits, mask), values)
    ref = torch.softmax(logits.masked_fill(~mask, float("-inf")), dim=-1).nan_to_num(0.0) @ values
    torch.testing.assert_close(out, ref)
    assert bool((out[0, 0, 2] == 0).all())
    torch.testing.assert_close(masked_softmax(logits, mask) @ values, ref)


def test_multi_head_attention_matches_torch() -> None:
    torch.manual_seed(0)
    ours = MultiHeadAttention(dim=16, heads=4).eval()
    ref = torch.nn.MultiheadAttention(embed_dim=16, num_heads=4, batch_first=True).eval()
    with torch.no_grad():
        ref.in_proj_weight.copy_(torch.cat([ours.q.weight, ours.kv.weight]))
        ref.in_proj_bias.copy_(torch.cat([ours.q.bias, ours.kv.bias]))
        ref.out_proj.weight.copy_(ours.out.weight)
        ref.out_proj.bias.copy_(ours.out.bias)
        x, mem = torch.randn(2, 5, 16), torch.randn(2, 7, 16)
        mask = torch.rand(2, 5, 7) > 0.4
        mask[..., 0] = True  # torch's attention gives NaN for a query without keys
        got = ours(x=x, memory=mem, mask=mask)
        want = ref(x, mem, mem, attn_mask=~mask.repeat_interleave(4, dim=0), need_weights=False)[0]
    torch.testing.assert_close(got, want, atol=1e-5, rtol=1e-5)
