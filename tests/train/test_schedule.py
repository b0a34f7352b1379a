import pytest
import torch

from labelgen.testing.train_batches import synthetic_batches
from labelgen.train.loop import train
from labelgen.train.model import GESS
from labelgen.train.schedule import lr_factor
from labelgen.train.train_recipe import OptimConfig

from .test_loop import tiny_config


def factors(optim: OptimConfig, total: int) -> list[float]:
    at = lr_factor(optim, total)
    return [at(step) for step in range(total + 2)]


def test_linear_decay_to_the_final_factor():
    assert factors(OptimConfig(final_lr_factor=0.1), 10)[::5] == pytest.approx([1.0, 0.55, 0.1])


def test_cosine_and_step_schedules():
    cosine = factors(OptimConfig(schedule="cosine", final_lr_factor=0.0), 4)
    assert cosine[:5] == pytest.approx([1.0, 0.853553, 0.5, 0.146447, 0.0], abs=1e-6)
    step = factors(OptimConfig(schedule="step", step_every=2, step_gamma=0.5), 5)
    assert step[:6] == pytest.approx([1.0, 1.0, 0.5, 0.5, 0.25, 0.25])


def test_warmup_ramps_up_then_decays_over_the_rest():
    values = factors(OptimConfig(warmup_steps=3, final_lr_factor=0.0), 7)
    assert values[:8] == pytest.approx([0.25, 0.5, 0.75, 1.0, 0.75, 0.5, 0.25, 0.0])


def test_resuming_with_more_steps_continues_the_schedule(tmp_path):
    """--steps 4, then --resume --steps 6: steps 5 and 6 at lr x (1 - 4/6) and x (1 - 5/6)."""
    batches = synthetic_batches(1, 1, hw=(16, 16), n_points=8)
    torch.manual_seed(0)
    train(GESS(tiny_config(4).model), batches, tiny_config(4), tmp_path, progress=False)
    rows = train(GESS(tiny_config(6).model), batches, tiny_config(6), tmp_path, resume=True, progress=False).read()
    lrs = [row["lr"] for row in rows]
    assert lrs == pytest.approx([1e-3, 0.75e-3, 0.5e-3, 0.25e-3, 1e-3 / 3, 1e-3 / 6])
