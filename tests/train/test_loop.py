import itertools
import math

import pytest
import torch

from labelgen.errors import ConfigError, InputError, LabelgenError
from labelgen.testing.train_batches import synthetic_batches, synthetic_pair
from labelgen.train.log import RowLog
from labelgen.train.loop import checkpoint_path, epoch_batches, train
from labelgen.train.model import GESS
from labelgen.train.train_recipe import Config, ModelConfig

TERMS = ("det", "des", "normal", "seg", "sta")


def tiny_config(steps: int, **train) -> Config:
    config = Config()
    config.model = ModelConfig(widths=[8, 16, 16, 32], depths=[1, 1, 1], fused=16, descriptor_dim=16)
    config.train.steps = steps
    for key, value in train.items():
        setattr(config.train, key, value)
    return config


@pytest.fixture
def one_thread():
    """Tiny convolutions run fastest single-threaded, and the test machine's cores are shared."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_tiny_model_overfits_four_pairs(tmp_path, one_thread):
    torch.manual_seed(0)
    config = tiny_config(40)
    config.optim.lr = 3e-3
    config.optim.final_lr_factor = 1.0
    batches = synthetic_batches(1, 4, hw=(32, 32))
    rows = train(GESS(config.model), batches, config, tmp_path, progress=False).read()
    first, last = rows[:3], rows[-3:]
    for term in TERMS + ("total",):
        start = sum(r[term] for r in first) / 3
        end = sum(r[term] for r in last) / 3
        assert end < 0.7 * start, (term, start, end)
    assert math.degrees(rows[-1]["normal"]) < 10.0
    assert {p.name for p in tmp_path.iterdir()} >= {"losses.csv", "losses.jsonl", "losses.png", "checkpoints"}
    header = (tmp_path / "losses.csv").read_text().splitlines()[0].split(",")
    assert header == ["step", "epoch", "lr", "grad_norm", *TERMS, "total"]
    assert len((tmp_path / "losses.csv").read_text().splitlines()) == 41


class Crash(Exception):
    pass


def _crashing(batches, after: int):
    """An EpochSource over `batches` that raises once `after` batches were handed out in total."""
    counter = itertools.count()

    def source(epoch, start):
        for batch in itertools.islice(batches, start, None):
            if next(counter) == after:
                raise Crash
            yield batch

    return source


def test_resume_continues_with_the_same_next_loss(tmp_path, one_thread):
    batches = synthetic_batches(2, 2, hw=(16, 16), n_points=8)
    config = tiny_config(6, checkpoint_every=3)
    torch.manual_seed(0)
    straight = train(GESS(config.model), batches, config, tmp_path / "a", progress=False).read()

    torch.manual_seed(0)
    with pytest.raises(Crash):
        train(GESS(config.model), _crashing(batches, after=4), config, tmp_path / "b", steps_per_epoch=2,
              progress=False)
    assert torch.load(checkpoint_path(tmp_path / "b"), weights_only=True)["step"] == 3
    torch.manual_seed(123)  # a fresh process: the checkpoint, not the seed, decides
    resumed = train(GESS(config.model), batches, config, tmp_path / "b", resume=True, progress=False).read()
    assert [r["step"] for r in resumed] == [1, 2, 3, 4, 5, 6]
    for a, b in zip(straight, resumed):
        assert a["lr"] == pytest.approx(b["lr"])
        assert a["total"] == pytest.approx(b["total"], rel=1e-5), (a, b)


def test_resume_without_checkpoint_is_a_clear_error(tmp_path):
    config = tiny_config(1)
    with pytest.raises(InputError, match="checkpoint not found") as caught:
        train(GESS(config.model), synthetic_batches(1, 1, hw=(16, 16)), config, tmp_path, resume=True,
              progress=False)
    assert "without --resume" in caught.value.hint


def test_resume_past_the_steps_asked_for_is_refused_before_anything_is_written(tmp_path, one_thread):
    batches = synthetic_batches(1, 2, hw=(16, 16), n_points=8)
    config = tiny_config(2)
    train(GESS(config.model), batches, config, tmp_path, progress=False)
    saved = (tmp_path / "config.yaml").read_text()
    with pytest.raises(ConfigError, match="at step 2, past the 1 steps") as caught:
        train(GESS(config.model), batches, tiny_config(1), tmp_path, resume=True, progress=False)
    assert "--steps 2" in caught.value.hint and (tmp_path / "config.yaml").read_text() == saved


def test_epoch_batches_resumes_mid_epoch_without_the_skipped_items():
    dataset = [synthetic_pair((16, 16), 4, seed=i) for i in range(5)]
    source, per_epoch = epoch_batches(dataset, 2, seed=7)
    assert per_epoch == 2
    full = [b["view0"]["image"] for b in source(0, 0)]
    tail = [b["view0"]["image"] for b in source(0, 1)]
    assert len(full) == 2 and len(tail) == 1
    torch.testing.assert_close(full[1], tail[0])
    other_epoch = [b["view0"]["image"] for b in source(1, 0)]
    assert not all(torch.equal(a, b) for a, b in zip(full, other_epoch))


def test_empty_source_is_a_clear_error(tmp_path):
    config = tiny_config(2)
    with pytest.raises(InputError, match="no batches"):
        train(GESS(config.model), [], config, tmp_path, steps_per_epoch=1, progress=False)


def test_grad_clip_bounds_the_gradient_and_the_log_keeps_the_norm_before(tmp_path, one_thread):
    config = tiny_config(1)
    config.optim.grad_clip = 1e-3
    model = GESS(config.model)
    row = train(model, synthetic_batches(1, 2, hw=(16, 16)), config, tmp_path, progress=False).read()[0]
    after = torch.nn.utils.get_total_norm([p.grad for p in model.parameters() if p.grad is not None])
    assert row["grad_norm"] > 1e-2 and float(after) == pytest.approx(1e-3, rel=1e-3)


def test_keep_last_keeps_the_newest_step_checkpoints(tmp_path, one_thread):
    config = tiny_config(4, checkpoint_every=1, keep_last=2)
    train(GESS(config.model), synthetic_batches(1, 1, hw=(16, 16)), config, tmp_path, progress=False)
    names = sorted(p.name for p in (tmp_path / "checkpoints").iterdir())
    assert names == ["last.pt", "step-0000003.pt", "step-0000004.pt"]
    assert torch.load(tmp_path / "checkpoints" / "step-0000003.pt", weights_only=True)["step"] == 3


def test_half_precision_needs_cuda(tmp_path):
    config = tiny_config(1, precision="bf16")
    with pytest.raises(ConfigError, match="train.precision=bf16 needs a CUDA device"):
        train(GESS(config.model), synthetic_batches(1, 1, hw=(16, 16)), config, tmp_path, progress=False)


def test_a_non_finite_loss_names_its_step(tmp_path, one_thread):
    batches = synthetic_batches(3, 1, hw=(16, 16))
    batches[2]["view0"]["image"][:] = float("nan")
    config = tiny_config(3, log_every=10)
    with pytest.raises(LabelgenError, match="non-finite loss at step 3") as caught:
        train(GESS(config.model), batches, config, tmp_path, progress=False)
    assert caught.value.kind == "non_finite_loss"
    assert [row["step"] for row in RowLog(tmp_path).read()] == [1]  # step 1 was flushed, 2-3 were pending


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("precision", ["bf16", "fp16"])
def test_mixed_precision_trains_on_cuda(tmp_path, precision):
    config = tiny_config(3, precision=precision)
    rows = train(GESS(config.model), synthetic_batches(1, 2, hw=(32, 32)), config, tmp_path, device="cuda",
                 progress=False).read()
    assert len(rows) == 3 and all(math.isfinite(row["total"]) for row in rows)
    state = torch.load(checkpoint_path(tmp_path), weights_only=True)
    assert ("scaler" in state) == (precision == "fp16")


def test_micro_batches_cut_every_field_and_refuse_a_batch_that_does_not_divide():
    from labelgen.errors import ShapeError
    from labelgen.train.loop import micro_batches

    [batch] = synthetic_batches(1, 4, hw=(16, 16), n_points=8)
    batch["names"] = ["a", "b", "c", "d"]
    first, second = micro_batches(batch, 2)
    assert first["names"] == ["a", "b"] and second["names"] == ["c", "d"]
    assert torch.equal(torch.cat([first["view0"]["image"], second["view0"]["image"]]), batch["view0"]["image"])
    with pytest.raises(ShapeError, match="grad_accum=3"):
        micro_batches(batch, 3)
