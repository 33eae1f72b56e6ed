"""Loss behaviour: decreases on a tiny overfit set; masked agents do not count; CLI smoke run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from silmhelpers import random_batch, write_apollo_files

from silm import SILMError
from silm.checkpoint import load_checkpoint
from silm.cli import main
from silm.config import SILMConfig
from silm.losses import laplace_nll, silm_loss, winner_mode
from silm.model import SILM
from silm.modules.decoder import ModelOutput
from silm.train import init_weights, targets

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"


def test_laplace_nll_value() -> None:
    v = laplace_nll(torch.tensor(1.0), torch.tensor(2.0), torch.tensor(3.0))
    assert float(v) == pytest.approx(np.log(4.0) + 1.0)


def test_winner_mode_is_min_ade() -> None:
    fut = torch.zeros(1, 2, 2)
    loc = torch.stack([torch.ones(1, 2, 2), torch.zeros(1, 2, 2), 3 * torch.ones(1, 2, 2)], dim=1)
    assert winner_mode(loc, fut).tolist() == [1]


def test_loss_ignores_agents_outside_mask() -> None:
    b, n, m, f = 1, 3, 2, 4
    out = ModelOutput(torch.zeros(b, n, m, f, 2), torch.ones(b, n, m, f, 2), torch.zeros(b, n, m))
    fut = torch.zeros(b, n, f, 2)
    mask = torch.tensor([[True, True, False]])
    base = silm_loss(out, fut, mask)
    fut2 = fut.clone()
    fut2[0, 2] = 1000.0
    assert float(silm_loss(out, fut2, mask).total) == pytest.approx(float(base.total))
    assert base.num_agents == 2


def test_loss_decreases_on_tiny_overfit_set() -> None:
    torch.manual_seed(0)
    cfg = SILMConfig(dropout=0.0, hidden_dim=32, si_dim=16)
    model = SILM(cfg)
    batch = random_batch(b=2, n=4, seed=3)
    fut, full = targets(batch)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(60):
        terms = silm_loss(model(batch), fut, full)
        opt.zero_grad()
        terms.total.backward()
        opt.step()
        losses.append(float(terms.total.detach()))
    assert losses[-1] < losses[0] - 2.0


@pytest.mark.data
def test_cli_train_smoke_and_resume(tmp_path: Path) -> None:
    apollo = DATA / "apolloscape"
    if not apollo.exists():
        pytest.skip(f"ApolloScape data absent at {apollo}")
    out = tmp_path / "m.pt"
    args = [
        "train",
        "--dataset",
        "apolloscape",
        "--data",
        str(apollo),
        "--out",
        str(out),
        "--epochs",
        "1",
        "--max-batches",
        "2",
    ]
    assert main(args) == 0
    model, meta = load_checkpoint(out)
    assert meta["epoch"] == 1 and model.cfg.epochs == 1
    assert Path(str(out) + ".last").exists()
    assert main([*args, "--resume"]) == 0  # already complete: resumes and stops


def test_cli_train_smoke_on_synthetic_files(tmp_path: Path) -> None:
    rows = []
    for f in range(16):
        rows.append(f"{f} 1 1 {f * 1.0:.3f} 0.0 0.0 4.0 2.0 1.5 0.0")
        rows.append(f"{f} 2 3 5.0 {f * 0.5:.3f} 0.0 0.5 0.5 1.7 0.0")
    data = tmp_path / "apollo"
    data.mkdir()
    for name in ("result_9001_1_frame.txt", "result_9060_1_frame.txt"):
        (data / name).write_text("\n".join(rows) + "\n")
    out = tmp_path / "m.pt"
    log = tmp_path / "log.jsonl"
    args = [
        "train",
        "--dataset",
        "apolloscape",
        "--data",
        str(data),
        "--out",
        str(out),
        "--epochs",
        "2",
        "--log-jsonl",
        str(log),
    ]
    assert main(args) == 0
    rows_out = [line for line in log.read_text().splitlines() if line]
    assert len(rows_out) == 2
    model, meta = load_checkpoint(out)
    assert meta["dataset"] == "apolloscape" and model.cfg.use_si


def test_class_weights_weight_the_agents() -> None:
    torch.manual_seed(0)
    net = SILM(SILMConfig(dropout=0.0)).eval()
    batch = random_batch(b=2, n=6)
    fut, full = targets(batch)
    out = net(batch)
    plain = silm_loss(out, fut, full)
    uniform = silm_loss(out, fut, full, torch.full(full.shape, 3.0))
    torch.testing.assert_close(uniform.total, plain.total)
    # all the weight on one agent: the loss of that agent alone
    only = torch.zeros(full.shape)
    first = full.nonzero()[0]
    only[first[0], first[1]] = 1.0
    one_mask = torch.zeros_like(full)
    one_mask[first[0], first[1]] = True
    torch.testing.assert_close(
        silm_loss(out, fut, full, only).total, silm_loss(out, fut, one_mask).total
    )


def test_class_weights_config_is_checked() -> None:
    with pytest.raises(SILMError):
        SILMConfig(loss_class_weights=(1.0, 2.0))
    assert SILMConfig(loss_class_weights=(1.0, 1.0, 4.0, 2.0)).loss_class_weights[2] == 4.0


def test_cli_fine_tune_from_weights_selected_by_wsfde(tmp_path: Path) -> None:
    data = write_apollo_files(
        tmp_path / "apollo", ["result_9001_1_frame.txt", "result_9060_1_frame.txt"], frames=16
    )
    base = ["train", "--dataset", "apolloscape", "--data", str(data), "--epochs", "1"]
    first, tuned = tmp_path / "a.pt", tmp_path / "b.pt"
    assert main([*base, "--out", str(first)]) == 0
    args = ["--init", str(first), "--class-weights", "1,1,4,2", "--select-by", "WSFDE"]
    assert main([*base, "--out", str(tuned), *args]) == 0
    model, meta = load_checkpoint(tuned)
    assert model.cfg.loss_class_weights == (1.0, 1.0, 4.0, 2.0)
    assert np.isfinite(meta["val"]["WSFDE"])


def test_init_weights_copies_what_fits_and_names_the_rest() -> None:
    torch.manual_seed(0)
    src = SILM(SILMConfig(si_dim=32))
    dst = SILM(SILMConfig(si_dim=16))
    fresh = init_weights(dst, src.state_dict())
    assert fresh and all(k.startswith("si.") for k in fresh), fresh
    torch.testing.assert_close(dst.local.qkv.weight, src.local.qkv.weight)
    assert not torch.equal(dst.si.out.weight[:, :16], src.si.out.weight[:, :16])
    with pytest.raises(SILMError, match="no weight"):
        init_weights(dst, {"unrelated": torch.zeros(3)})


def test_old_configs_keep_four_si_heads() -> None:
    data = SILMConfig().to_dict()
    del data["si_heads"]
    assert SILMConfig.from_dict(data).si_heads == data["num_heads"] == 4
    assert SILMConfig().si_heads == 1
